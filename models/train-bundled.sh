#!/usr/bin/env bash
# Rebuilds the bundled models from scratch on synthetic data, for grasps, objects and hands
# they have not seen (docs/results.md):
# - corpora from several simulated hands (`--hand-seed`: every taxel's baseline, gain and
#   crosstalk drawn anew, the trials' `--seed` equal to it):
#   - recognition on hands 1, 7, 8, 9 and 10, 30 trials per object each, one dataset;
#   - properties on those, 11-25 and 31-50, 1 000 drawn objects a hand (`--drawn-objects`:
#     each its own body, mass, stiffness and friction inside its classes; docs/data.md), one
#     trial and 20 samples each (40 000 objects, 800 000 samples; hands 26-30 are left for
#     measuring). None of the 45 catalogue objects is trained on, so every catalogue
#     trial is an object the model never saw. A hand at a time, its bags deleted once its
#     dataset is written, the hands' datasets then merged (`tactile dataset --merge`);
# - datasets with the driver's tare calibration (`--calibration tare`, the default);
# - the architecture IV recognition model and the property model, each trained from a fresh
#   initialisation, both selecting their epoch on whole held-out trials (the default
#   `--protocol trial`). The paper's transfer (convolutions copied from the recognition model
#   and frozen) scored 4-7 points lower on fresh trials (docs/results.md). The property
#   model keeps the paper's nine sigmoids (PROPERTY_HEAD=softmax for one softmax per
#   property, which scored as well on held-out trials and 0.3-3 points lower on fresh
#   corpora) and learns at 3e-4;
# - evaluation on the held-out trials.
# Everything is seeded: the same commit gives the same files. Recognition's learning rate is
# 1e-3, not the paper's 1e-4: both reach the same held-out plateau here (docs/results.md),
# and a 2-core CPU affords the first. Fresh trials and fresh hands are measured by
# crates/tactile/tests/bundled_models.rs and the commands in docs/results.md.
#
# usage: models/train-bundled.sh [WORK_DIR]   (default target/bundled; needs about 8 GB at
#        most; on 2 cores the property corpus took about 65 minutes (one hand's bags, 3 GB, at a
#        time, with other work beside it) and its training 9; the recognition corpus and
#        training come on top)
# TASKS (default "object properties") picks the models to rebuild; STOP_AFTER_DATA=1 stops
# once the datasets exist; KEEP_BAGS=1 keeps the property bags; DRAWN_OBJECTS (default 1000)
# is the drawn objects per hand; ANSWER_AFTER (default 0.2) is the property datasets'
# `--answer-after`, the first frame of each grasp sampled (1.5, the daemon's answer time, made
# a model no better on fresh corpora; docs/results.md; give it a work folder of its own, since
# the hands' datasets there are reused); TRAIN_BACKEND (default fast) is
# `tactile train --backend`; TACTILE names a prebuilt binary.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
work=${1:-target/bundled}
backend=${TRAIN_BACKEND:-fast}
tasks=${TASKS:-object properties}
object_hands="1 7 8 9 10"
property_hands="1 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 $(seq -s ' ' 31 50)"
drawn=${DRAWN_OBJECTS:-1000}
answer_after=${ANSWER_AFTER:-0.2}
# TACTILE names a prebuilt binary to use instead of building target/release/tactile.
if [ -n "${TACTILE:-}" ]; then
    t=$TACTILE
else
    cargo build --release -p tactile
    t=target/release/tactile
fi
mkdir -p "$work"
for task in $tasks; do
    [ -f "$work/$task.safetensors" ] && continue
    if [ "$task" = object ]; then
        dirs=()
        for h in $object_hands; do
            d="$work/object-hand$h"
            if [ ! -f "$d/trials.csv" ]; then
                rm -rf "$d"
                "$t" sim --task object --out "$d" --seed "$h" --hand-seed "$h"
            fi
            dirs+=("$d")
        done
        "$t" dataset "${dirs[@]}" --out "$work/object.safetensors" --seed 1
    else
        # A hand at a time: its bags (about 4 MB a trial, 4 GB a hand) go once its samples
        # are drawn, so the work folder never holds more than one hand's; the hands' datasets
        # are then merged, with the splits drawn over the whole.
        parts=()
        for h in $property_hands; do
            d="$work/properties-hand$h"
            part="$work/properties-hand$h.safetensors"
            parts+=("$part")
            [ -f "$part" ] && continue
            if [ ! -f "$d/trials.csv" ]; then
                rm -rf "$d"
                "$t" sim --task properties --out "$d" --seed "$h" --hand-seed "$h" \
                    --drawn-objects "$drawn" --trials 1
            fi
            "$t" dataset "$d" --out "$part" --seed 1 --samples-per-trial 20 \
                --input grasp-relative --answer-after "$answer_after"
            [ -n "${KEEP_BAGS:-}" ] || rm -rf "$d"
        done
        "$t" dataset --merge "${parts[@]}" --out "$work/properties.safetensors" --seed 1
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
            --property-head "${PROPERTY_HEAD:-sigmoid}"
        "$t" eval --model models/ms-cnn-iv-properties.safetensors \
            --data "$work/properties.safetensors"
    fi
done
