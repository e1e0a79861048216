#!/usr/bin/env bash
# Simulated TuSimple-camera check: two TuSimple-format sets with exact labels (the lines' courses), seen
# through the `tusimple` preset on the realistic scene, and each model's TuSimple / CULane figures on them.
# Usage: scripts/sim_tusimple_check.sh OUT [MODEL ...]   (default models: dsunet unet)
set -euo pipefail
out=${1:?usage: scripts/sim_tusimple_check.sh OUT [MODEL ...]}; shift
models=("$@"); [ ${#models[@]} -eq 0 ] && models=(dsunet unet)
here=$(cd "$(dirname "$0")/.." && pwd)
common=(--camera tusimple --scene "$here/scenes/tusimple_camera.toml" --format tusimple --agents 10 --split val --quiet)
bulletdrive collect --tracks train-7,train-8 --frames 80 --seed 900 --frames-per-unit 20 --out "$out/simtusC" "${common[@]}"
bulletdrive collect --tracks train-7,train-8,train-1,train-3 --frames 120 --seed 901 --frames-per-unit 4 --out "$out/simtusC2" "${common[@]}"
for m in "${models[@]}"; do
  for s in simtusC simtusC2; do
    bulletdrive eval-seg --model "$m" --data "$out/$s/label_data.json" --camera tusimple --quiet --out "$out/eval_$(basename "$m" .safetensors)_$s"
  done
done
