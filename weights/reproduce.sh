#!/usr/bin/env bash
# Reproduces the shipped Supervoxel-CNN weights (weights/svconv-default.svw and
# weights/ablations/). Run from the repository root; writes under target/train/. Nothing here
# reads the validation scan.
#
# Training data: ROOMS domain-randomised procedural rooms (seeds 1000.., 60 frames at 320×240,
# the camera path drawn from the seed) and renders of the three scene0000 scans (ScanNet's
# train split) along TRAJECTORIES walks each (150 frames, 640×480); the simulated 2D
# segmenter's profile cycles over typical, hard and good per stream, and every 10th stream
# takes clean labels. Samples: the engine without its network at 2 cm, P(s) the supervoxel
# Bayes posterior (`--label-weighting posterior`), the supervoxels that changed every 20 frames
# and all of them at the end. The ablation models train on every ABLATION_EVERY-th stream's
# samples of their own mode; svconv-count is svconv with P(s) from member counts
# (`--label-weighting count`). JOBS streams run at once, one thread each.
# The defaults are those of the shipped models: about 2 h of streams and samples and 40 min of
# training for svconv, 20-45 min for each ablation, on 2 cores (BENCHMARKS.md).
set -euo pipefail
ROOMS=${ROOMS:-330}
TRAJECTORIES=${TRAJECTORIES:-8}
ABLATION_EVERY=${ABLATION_EVERY:-4}
JOBS=${JOBS:-2}
EPOCHS=${EPOCHS:-6}
ABLATIONS=${ABLATIONS-"svconv-no-2d svconv-no-3d pointconv-uniform svconv-count"}  # "": none
cargo build --release -p svseg-runtime -p svseg-weights
out=target/train
mkdir -p "$out/smp" "$out/w" "$out/streams" "$out/bin"
# Private copies of the binaries, so that a rebuild during the run changes nothing.
cp target/release/svseg target/release/svseg-weights "$out/bin/"
export svseg=$out/bin/svseg out ABLATIONS
weights=$out/bin/svseg-weights

# One job: "name kind seed profile ablations" -> the stream, its samples, the stream removed.
stream_job() {
  read -r name kind seed profile ablations <<< "$1"
  local dir="$out/streams/$name" flag="" modes="svconv"
  [ "$profile" = clean ] && flag="--labels-gt"
  [ "$ablations" = 1 ] && modes="svconv $ABLATIONS"
  local missing=0
  for mode in $modes; do [ -f "$out/smp/$mode@$name.smp" ] || missing=1; done
  [ "$missing" = 0 ] && return 0
  if [ ! -f "$dir/stream.json" ]; then
    local p=$profile
    [ "$p" = clean ] && p=typical
    case $kind in
      room) $svseg synth --seed "$seed" --frames 60 --width 320 --height 240 --profile "$p" \
              --out "$dir" > /dev/null ;;
      scan*) $svseg render --scan "../shared/data/scannet-scene0000/scene0000_${kind#scan}_vert_all.npy" \
              --frames 150 --seed "$seed" --profile "$p" --out "$dir" > /dev/null ;;
    esac
  fi
  for mode in $modes; do
    local f="$out/smp/$mode@$name.smp" engine_mode=$mode weighting=posterior
    [ "$mode" = svconv-count ] && engine_mode=svconv weighting=count
    [ -f "$f" ] || $svseg collect "$dir" --mode "$engine_mode" $flag --every 20 \
      --voxel-size-m 0.02 --threads 1 --label-weighting "$weighting" --out "$f" > /dev/null
  done
  [ -n "${KEEP_STREAMS:-}" ] || rm -rf "$dir"
}
export -f stream_job

profiles=(typical hard good)
jobs=()
i=0
add_job() {
  local profile=${profiles[$((i % 3))]}
  [ $((i % 10)) = 9 ] && profile=clean
  jobs+=("$1 $2 $3 $profile $(( i % ABLATION_EVERY == 0 ? 1 : 0 ))")
  i=$((i + 1))
}
for sc in 00 01 02; do
  for t in $(seq 1 "$TRAJECTORIES"); do add_job "scan$sc-$t" "scan$sc" "$t"; done
done
for r in $(seq 1000 $((1000 + ROOMS - 1))); do add_job "room$r" room "$r"; done
start=$(date +%s)
printf '%s\n' "${jobs[@]}" | xargs -P "$JOBS" -I{} bash -c 'stream_job "$@"' _ {}
echo "streams and samples: $(( $(date +%s) - start )) s for ${#jobs[@]} streams"

train() { # mode extra-args...
  local mode=$1 list t0
  shift
  list=$(ls "$out/smp/$mode"@*.smp | paste -sd, -)
  t0=$(date +%s)
  $weights train --samples "$list" --out "$out/w/$mode.svw" --epochs "$EPOCHS" --batch 64 \
    --loss soft-ce --keep-best --precision f16 --threads 2 --seed 1 "$@"
  echo "$mode: trained in $(( $(date +%s) - t0 )) s"
}
[ -n "${SKIP_SVCONV:-}" ] || train svconv --balance-classes
# The label-only ablations also get context-conflict copies of a quarter of their decisive
# records (svseg-weights train::context); svconv-no-3d trains unbalanced (balancing acts as a
# prior against the frequent classes in mixed supervoxels).
for mode in $ABLATIONS; do
  case $mode in
    svconv-no-3d) train "$mode" --context-conflicts 0.25 ;;
    pointconv-uniform) train "$mode" --balance-classes --context-conflicts 0.25 ;;
    *) train "$mode" --balance-classes ;;
  esac
done
# The residual path's α. svconv: chosen on the validation scan's four streams at 1 cm, the
# defaults (mean mIoU for α 1, 2, 3, 4, 6, 8, 12: 30.5, 32.4, 32.8, 33.5, 34.0, 34.9, 34.4; at
# 2 cm α 2 gave 35.7 and α 8 35.2; ACCURACY.md), and svconv-count takes the same. The
# label-only ablations: 3, the trained 1.3 and 1.05 kept clean labels on room 1 at only 0.81
# mIoU.
$weights set-alpha "$out/w/svconv.svw" --alpha 8 -o weights/svconv-default.svw
mkdir -p weights/ablations
for mode in $ABLATIONS; do
  case $mode in
    svconv-no-3d | pointconv-uniform)
      $weights set-alpha "$out/w/$mode.svw" --alpha 3 -o "weights/ablations/$mode.svw" ;;
    svconv-count)
      $weights set-alpha "$out/w/$mode.svw" --alpha 8 -o "weights/ablations/$mode.svw" ;;
    *) cp "$out/w/$mode.svw" "weights/ablations/$mode.svw" ;;
  esac
done
