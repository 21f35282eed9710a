#!/usr/bin/env bash
# Rebuilds the bundled models from scratch on synthetic data, for grasps and hands they have
# not seen (docs/results.md):
# - corpora from five simulated hands (`--hand-seed` 1, 7, 8, 9, 10: every taxel's baseline,
#   gain and crosstalk drawn anew), recognition 30 trials per object per hand, properties 6
#   trials per object per hand (30 samples each: many short-sampled trials generalise where
#   few long-sampled ones are memorised);
# - datasets with the driver's tare calibration (`--calibration tare`, the default);
# - the architecture IV recognition model, then the property model by transfer from it
#   (convolutions frozen), both selecting their epoch on whole held-out trials (the default
#   `--protocol trial`);
# - evaluation on the held-out trials.
# Everything is seeded: the same commit gives the same files. The learning rate is 1e-3, not
# the paper's 1e-4: both reach the same held-out plateau here (docs/results.md), and a
# 2-core CPU affords the first. Fresh trials and fresh hands are measured by
# crates/tactile/tests/bundled_models.rs and the commands in docs/results.md.
#
# usage: models/train-bundled.sh [WORK_DIR]   (default target/bundled; needs about 2 GB and,
#        on 2 cores, about 30 minutes)
# STOP_AFTER_DATA=1 stops once the datasets exist; TRAIN_BACKEND (default fast) is
# `tactile train --backend`; TACTILE names a prebuilt binary.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
work=${1:-target/bundled}
backend=${TRAIN_BACKEND:-fast}
hands="1 7 8 9 10"
# TACTILE names a prebuilt binary to use instead of building target/release/tactile.
if [ -n "${TACTILE:-}" ]; then
    t=$TACTILE
else
    cargo build --release -p tactile
    t=target/release/tactile
fi
mkdir -p "$work"
for task in object properties; do
    if [ ! -f "$work/$task.safetensors" ]; then
        dirs=()
        for h in $hands; do
            d="$work/$task-hand$h"
            if [ ! -f "$d/trials.csv" ]; then
                rm -rf "$d"
                if [ "$task" = object ]; then
                    "$t" sim --task object --out "$d" --seed "$h" --hand-seed "$h"
                else
                    "$t" sim --task properties --out "$d" --seed "$h" --hand-seed "$h" --trials 6
                fi
            fi
            dirs+=("$d")
        done
        if [ "$task" = object ]; then
            "$t" dataset "${dirs[@]}" --out "$work/$task.safetensors" --seed 1
        else
            "$t" dataset "${dirs[@]}" --out "$work/$task.safetensors" --seed 1 \
                --samples-per-trial 30
        fi
    fi
done
[ -n "${STOP_AFTER_DATA:-}" ] && exit 0
"$t" train --arch IV --task object --data "$work/object.safetensors" \
    --out models/ms-cnn-iv-object.safetensors --seed 1 --lr 1e-3 \
    --standardize joints --epochs 40 --patience 8 --backend "$backend"
"$t" train --arch IV --task properties --data "$work/properties.safetensors" \
    --out models/ms-cnn-iv-properties.safetensors --seed 1 \
    --transfer-from models/ms-cnn-iv-object.safetensors --lr 1e-3 --epochs 40 --patience 8 \
    --backend "$backend"
"$t" eval --model models/ms-cnn-iv-object.safetensors --data "$work/object.safetensors"
"$t" eval --model models/ms-cnn-iv-properties.safetensors --data "$work/properties.safetensors"
