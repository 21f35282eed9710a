#!/usr/bin/env bash
# Regenerates the pictures in docs/img from a small seeded synthetic corpus (2 trials of each
# of the 20 objects, seed 3) and the bundled recognition model: one saliency figure
# (docs/img/saliency-iv.png) and the confusion matrix (docs/img/confusion-iv.png).
#
# usage: docs/img/make-images.sh [WORK_DIR]   (default target/docs-img; about 30 MB)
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
