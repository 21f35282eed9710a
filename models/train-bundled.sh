#!/usr/bin/env bash
# Rebuilds the bundled models from scratch: simulates the default corpora (synthetic data),
# builds the datasets, trains the architecture IV recognition model, then the property model
# by transfer from it, and evaluates both. Everything is seeded: the same commit gives the
# same files. The learning rate is 1e-3, not the paper's 1e-4: on an earlier version of this
# simulator's corpus both reached the same held-out accuracy (79.3 % at 1e-4 after 210 epochs,
# 25 minutes; 79.2 % at 1e-3 after 43), and a 2-core CPU affords the second. The joint values
# are standardised with the training split's mean and spread (`--standardize joints`, the
# default of `tactile train`; docs/results.md says what it changes).
# The bundled files were trained with `--backend candle` (candle's autograd), so that is what
# this script runs by default, to reproduce them; TRAIN_BACKEND=fast trains 2-2.5x faster and
# gives the same networks up to floating-point rounding, which compounds over a run (other
# files; after 8 epochs of the object model, 92.08 % held-out against candle's 93.20 %).
#
# usage: models/train-bundled.sh [WORK_DIR]   (default target/bundled; needs about 700 MB)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
work=${1:-target/bundled}
seed=1
backend=${TRAIN_BACKEND:-candle}
cargo build --release -p tactile
t=target/release/tactile
mkdir -p "$work"
for task in object properties; do
    if [ ! -f "$work/$task.safetensors" ]; then
        rm -rf "$work/corpus-$task"
        "$t" sim --task "$task" --out "$work/corpus-$task" --seed "$seed"
        "$t" dataset "$work/corpus-$task" --out "$work/$task.safetensors" --seed "$seed"
    fi
done
"$t" baselines "$work/object.safetensors"
"$t" train --arch IV --task object --data "$work/object.safetensors" \
    --out models/ms-cnn-iv-object.safetensors --seed "$seed" --lr 1e-3 \
    --standardize joints --epochs 80 --patience 12 --backend "$backend"
"$t" train --arch IV --task properties --data "$work/properties.safetensors" \
    --out models/ms-cnn-iv-properties.safetensors --seed "$seed" \
    --transfer-from models/ms-cnn-iv-object.safetensors --lr 1e-3 --epochs 80 --patience 12 \
    --backend "$backend"
"$t" eval --model models/ms-cnn-iv-object.safetensors --data "$work/object.safetensors"
"$t" eval --model models/ms-cnn-iv-properties.safetensors --data "$work/properties.safetensors"
