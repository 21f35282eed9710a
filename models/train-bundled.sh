#!/usr/bin/env bash
# Rebuilds the bundled models from scratch on synthetic data, for grasps and hands they have
# not seen (docs/results.md):
# - corpora from several simulated hands (`--hand-seed`: every taxel's baseline, gain and
#   crosstalk drawn anew, the trials' `--seed` equal to it): recognition on hands 1, 7, 8, 9
#   and 10, 30 trials per object each; properties on those and 11-15, 6 trials per object
#   each, 30 samples a trial (many short-sampled trials generalise where the paper's two
#   long-sampled trials per object are memorised);
# - datasets with the driver's tare calibration (`--calibration tare`, the default);
# - the architecture IV recognition model and the property model, each trained from a fresh
#   initialisation, both selecting their epoch on whole held-out trials (the default
#   `--protocol trial`). The paper's transfer (convolutions copied from the recognition model
#   and frozen) scored 4-7 points lower on fresh trials (docs/results.md);
# - evaluation on the held-out trials.
# Everything is seeded: the same commit gives the same files. The learning rate is 1e-3, not
# the paper's 1e-4: both reach the same held-out plateau here (docs/results.md), and a
# 2-core CPU affords the first. Fresh trials and fresh hands are measured by
# crates/tactile/tests/bundled_models.rs and the commands in docs/results.md.
#
# usage: models/train-bundled.sh [WORK_DIR]   (default target/bundled; needs about 9.2 GB and,
#        on 2 cores, about 45 minutes)
# STOP_AFTER_DATA=1 stops once the datasets exist; TRAIN_BACKEND (default fast) is
# `tactile train --backend`; TACTILE names a prebuilt binary.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
work=${1:-target/bundled}
backend=${TRAIN_BACKEND:-fast}
tasks=${TASKS:-object properties}
object_hands="1 7 8 9 10"
property_hands="1 7 8 9 10 11 12 13 14 15"
drawn=${DRAWN_OBJECTS:-1000}
# TACTILE names a prebuilt binary to use instead of building target/release/tactile.
if [ -n "${TACTILE:-}" ]; then
    t=$TACTILE
else
    cargo build --release -p tactile
    t=target/release/tactile
fi
mkdir -p "$work"
for task in $tasks; do
    if [ ! -f "$work/$task.safetensors" ]; then
        dirs=()
        if [ "$task" = object ]; then hands=$object_hands; else hands=$property_hands; fi
        for h in $hands; do
            d="$work/$task-hand$h"
            if [ ! -f "$d/trials.csv" ]; then
                rm -rf "$d"
                if [ "$task" = object ]; then
                    "$t" sim --task object --out "$d" --seed "$h" --hand-seed "$h"
                else
                    "$t" sim --task properties --out "$d" --seed "$h" --hand-seed "$h" \
                        --drawn-objects "$drawn" --trials 1
                fi
            fi
            dirs+=("$d")
        done
        if [ "$task" = object ]; then
            "$t" dataset "${dirs[@]}" --out "$work/$task.safetensors" --seed 1
        else
            "$t" dataset "${dirs[@]}" --out "$work/$task.safetensors" --seed 1 \
                --samples-per-trial 20
            # About 4 MB of bags per trial: the dataset is all that training needs.
            [ -n "${KEEP_BAGS:-}" ] || rm -rf "${dirs[@]}"
        fi
    fi
done
[ -n "${STOP_AFTER_DATA:-}" ] && exit 0
for task in $tasks; do
    if [ "$task" = object ]; then
        "$t" train --arch IV --task object --data "$work/object.safetensors" \
            --out models/ms-cnn-iv-object.safetensors --seed 1 --lr 1e-3 \
            --standardize joints --epochs 40 --patience 8 --backend "$backend"
        "$t" eval --model models/ms-cnn-iv-object.safetensors --data "$work/object.safetensors"
    else
        "$t" train --arch IV --task properties --data "$work/properties.safetensors" \
            --out models/ms-cnn-iv-properties.safetensors --seed 1 --lr 3e-4 \
            --standardize joints --epochs 60 --patience 6 --backend "$backend" \
            --property-head "${PROPERTY_HEAD:-softmax}"
        "$t" eval --model models/ms-cnn-iv-properties.safetensors \
            --data "$work/properties.safetensors"
    fi
done
