#!/usr/bin/env bash
# Reproduces the shipped Supervoxel-CNN weights (weights/svconv-default.svw and
# weights/ablations/) and the ablation models used in ACCURACY.md. Run from the repository
# root; writes under target/train/.
# Takes about 30 min on 2 cores (streams ~15 min, collection ~3 min per mode, training ~4 min
# for svconv, ~2 min for each ablation).
set -euo pipefail
cargo build --release -p svseg-runtime -p svseg-weights
svseg=target/release/svseg
weights=target/release/svseg-weights
data=../shared/data/scannet-scene0000
out=target/train
mkdir -p "$out/smp" "$out/w"

# Training streams: procedural rooms 11-18 and the three scene0000 scans (ScanNet's train
# split), 150 frames each, with the `typical` simulated 2D segmenter (the default profile).
for s in 11 12 13 14 15 16 17 18; do
  [ -f "$out/room$s/stream.json" ] || $svseg synth --seed "$s" --frames 150 --out "$out/room$s"
done
for sc in 00 01 02; do
  [ -f "$out/scan$sc/stream.json" ] ||
    $svseg render --scan "$data/scene0000_${sc}_vert_all.npy" --frames 150 --out "$out/scan$sc"
done

# Two samples files per stream and mode, one with the stream's `typical` 2D labels and one
# with its per-pixel GT labels (`clean`), so the model learns to keep consistent labels and
# to correct noisy ones; the engine without its network, 2 cm voxels, label distributions by
# voxel count and the paper's network without the residual label path (the shipped models
# predate both; weights format 2 loads as exactly that), the supervoxels that
# changed every 30 frames and all of them at the end. `--recluster-changes 0`: the shipped
# models were trained on supervoxels clustered before drifted thick ones were re-clustered by
# default (issue 5), so this reproduces them; drop it to train on today's.
streams="room11 room12 room13 room14 room15 room16 room17 room18 scan00 scan01 scan02"
for mode in svconv svconv-no-bp svconv-no-2d svconv-no-3d pointconv-uniform; do
  files=()
  for s in $streams; do
    for labels in typical clean; do
      f="$out/smp/$labels-$mode-$s.smp"
      flag=""
      [ "$labels" = clean ] && flag="--labels-gt"
      [ -f "$f" ] || $svseg collect "$out/$s" --mode "$mode" $flag --every 30 --voxel-size-m 0.02 \
        --recluster-changes 0 --threads 1 --label-weighting count --out "$f"
      files+=("$f")
    done
  done
  list=$(IFS=,; echo "${files[*]}")
  epochs=8
  [ "$mode" = svconv ] || epochs=4
  # The two label-only ablations extrapolate where a small region's labels disagree with its
  # neighbours' (the wall slivers of scene0000_00 with clean labels, ACCURACY.md), so each gets
  # a context-conflict copy of 25 % of its decisive records (svseg-weights train::context).
  # svconv-no-3d (label distributions on supervoxel neighbours) also trains unbalanced: class
  # balancing (wall 0.49, curtain 0.83 here) acts as a prior against the frequent classes in
  # mixed supervoxels. pointconv-uniform (on Euclidean neighbours) keeps the balancing.
  extra="--balance-classes"
  [ "$mode" = svconv-no-3d ] && extra="--context-conflicts 0.25"
  [ "$mode" = pointconv-uniform ] && extra="--balance-classes --context-conflicts 0.25"
  $weights train --samples "$list" --out "$out/w/$mode.svw" --epochs "$epochs" --batch 64 \
    --loss soft-ce $extra --keep-best --precision f16 --threads 2 --seed 1 --no-residual
done
# svconv-no-crf runs the svconv model without the CRF.
cp "$out/w/svconv.svw" "$out/w/svconv-no-crf.svw"
cp "$out/w/svconv.svw" weights/svconv-default.svw
# The shipped ablation models: those whose network inputs differ from the full model's.
mkdir -p weights/ablations
for mode in svconv-no-2d svconv-no-3d pointconv-uniform; do
  cp "$out/w/$mode.svw" "weights/ablations/$mode.svw"
done
