#!/usr/bin/env bash
# ACCURACY.md's first table: every mode on the ScanNet validation scan scene0451_01 (two
# trajectories × two simulated 2D profiles; never trained on) and on procedural test rooms
# 1-3, at 2 cm and 1 cm, with the shipped weights (or those in WEIGHTS_DIR/<mode>.svw), plus
# the label-path ablations (svconv with the models in ABLATIONS_DIR, if given). Writes
# target/accuracy/<voxel>/<stream>/compare.* and target/accuracy/table-<voxel>.md.
# Usage: bash weights/accuracy.sh [0.02 0.01]   (about 15 min at 2 cm, 40 at 1 cm, 2 cores)
set -euo pipefail
cargo build --release -p svseg-runtime
svseg=target/release/svseg
val=../shared/data/scannet-val/scene0451_01_vert_all.npy
out=target/accuracy
frames=${FRAMES:-300}
modes=sf,psf,maxpool,svconv,svconv-no-bp,svconv-no-2d,svconv-no-3d,svconv-no-crf,pointconv-uniform
mkdir -p "$out/streams"
streams=()
for seed in 5 6; do
  for profile in typical hard; do
    s="val-$profile-$seed"
    [ -f "$out/streams/$s/stream.json" ] ||
      $svseg render --scan "$val" --frames "$frames" --profile "$profile" --seed "$seed" \
        --out "$out/streams/$s" > /dev/null
    streams+=("$s")
  done
done
for room in 1 2 3; do
  s="room$room"
  [ -f "$out/streams/$s/stream.json" ] ||
    $svseg synth --seed "$room" --frames 150 --out "$out/streams/$s" > /dev/null
  streams+=("$s")
done
weights_dir=()
[ -n "${WEIGHTS_DIR:-}" ] && weights_dir=(--weights-dir "$WEIGHTS_DIR")
for voxel in "${@:-0.02}"; do
  for s in "${streams[@]}"; do
    d="$out/$voxel/$s"
    $svseg compare "$out/streams/$s" --out "$d" --modes "$modes" --voxel-size-m "$voxel" \
      --threads 2 "${weights_dir[@]}" > /dev/null
    for w in "${ABLATIONS_DIR:-/nonexistent}"/*.svw; do
      [ -f "$w" ] || continue
      name=$(basename "$w" .svw)
      $svseg compare "$out/streams/$s" --out "$d/$name" --modes svconv --weights "$w" \
        --voxel-size-m "$voxel" --threads 2 > /dev/null
    done
  done
  python3 - "$out/$voxel" "${streams[@]}" > "$out/table-$voxel.md" <<'PY'
import json, os, sys
root, streams = sys.argv[1], sys.argv[2:]
rows = {}
for s in streams:
    d = os.path.join(root, s)
    entries = json.load(open(os.path.join(d, "compare.json")))
    for sub in sorted(os.listdir(d)):
        j = os.path.join(d, sub, "compare.json")
        if os.path.isfile(j):
            for e in json.load(open(j)):
                e["mode"] = sub
                entries.append(e)
    for e in entries:
        rows.setdefault(e["mode"], {})[s] = e
val = [s for s in streams if s.startswith("val")]
rooms = [s for s in streams if s.startswith("room")]
print("| mode | " + " | ".join(streams) + " | val mean | rooms mean | max invented % (val) |")
print("|---" * (len(streams) + 4) + "|")
for mode, r in rows.items():
    if not all(s in r for s in streams):
        continue
    mean = lambda ss: sum(100 * r[s]["miou"] for s in ss) / max(len(ss), 1)
    invented = max(100 * r[s]["invented"] for s in val) if val else 0.0
    cells = " | ".join(f"{100 * r[s]['miou']:.1f}" for s in streams)
    print(f"| {mode} | {cells} | {mean(val):.1f} | {mean(rooms):.1f} | {invented:.2f} |")
PY
  cat "$out/table-$voxel.md"
done
