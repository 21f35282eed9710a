#!/usr/bin/env bash
# Regenerates the pictures in docs/img from a small seeded synthetic corpus (2 trials of each
# of the 20 objects, seed 3) and the bundled recognition model: one saliency figure
# (docs/img/saliency-iv.png) and the confusion matrix (docs/img/confusion-iv.png); then the
# reliability of the bundled property model (docs/img/reliability-properties.png).
#
# usage: docs/img/make-images.sh [WORK_DIR]   (default target/docs-img; about 30 MB, and 520 MB for the property corpus)
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
cd "$root"
work=${1:-target/docs-img}
cargo build --release -p tactile
t=target/release/tactile
rm -rf "$work" && mkdir -p "$work"
"$t" sim --task object --trials 2 --seed 3 --out "$work/corpus"
"$t" dataset "$work/corpus" --out "$work/object.safetensors"
model=models/ms-cnn-iv-object.safetensors
"$t" saliency --model "$model" --data "$work/object.safetensors" --class snack_pack \
    --samples 1 --out "$work/saliency"
cp "$work"/saliency/saliency-*-snack_pack.png docs/img/saliency-iv.png
"$t" eval --model "$model" --data "$work/object.safetensors" --plots "$work/plots"
cp "$work/plots/confusion.png" docs/img/confusion-iv.png
# The reliability of the bundled property model's answers on 200 objects it never saw, on a
# hand it was not trained on (docs/results.md, `d-h4`): docs/img/reliability-properties.png.
"$t" sim --task properties --out "$work/d-h4" --seed 54 --hand-seed 4 --drawn-objects 200 \
    --object-seed 54 --trials 1
"$t" dataset "$work/d-h4" --out "$work/d-h4.safetensors" --samples-per-trial 30 --seed 1 \
    --input grasp-relative
"$t" eval --model models/ms-cnn-iv-properties.safetensors --data "$work/d-h4.safetensors" \
    --split all --plots "$work/plots-properties"
cp "$work/plots-properties/reliability.png" docs/img/reliability-properties.png
