#!/usr/bin/env bash
# Reproduces the paper's architecture comparisons on the simulator's corpora (synthetic data):
#   Fig. 6    recognition accuracy and variance of the nine architectures I..IX;
#   Fig. 9(a) property accuracy without and with transfer for I, III, IV, VI, VII;
#   Fig. 11   ROC AUC per property label of each of those property models.
# Uses the datasets that models/train-bundled.sh builds (default target/bundled) and the
# bundled models' training settings. Writes models, `tactile eval --json` files and plots
# (fig6.png, fig7.png, fig9a.png) into WORK_DIR, and prints one table per figure.
#
# usage: launch-scripts/paper-figures.sh [DATA_DIR] [WORK_DIR]
#        (defaults target/bundled and target/figures; about 45 minutes on 2 cores)
# FIG9_EPOCHS (default 8) bounds the property trainings without transfer, which train every
# layer on 23 571 samples and take the longest; FIG9_TRANSFER_EPOCHS (default 40) those with
# transfer, which train FC1 and the output only and are several times faster per epoch.
# FIG6_ARCHS (default all nine) picks the recognition models to train; Fig. 9(a) needs at
# least I III IV VI VII (its transfer sources), and Fig. 6's table and plots need all nine.
# Every training and evaluation asks for the paper's splits (`--protocol paper`: train / test,
# transfer_train / transfer_test for the transferred models), as the figures of
# docs/results.md were made; the default of `tactile train` and `eval` is now whole held-out
# trials (trial_train / trial_test).
# TRAIN_BACKEND (default fast) is `tactile train --backend`: the figures in docs/results.md
# were made with `candle` (before the fast training step existed); `fast` gives the same
# networks up to floating-point rounding, which compounds over a run.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
data=${1:-target/bundled}
backend=${TRAIN_BACKEND:-fast}
work=${2:-target/figures}
fig9_epochs=${FIG9_EPOCHS:-8}
fig9_transfer_epochs=${FIG9_TRANSFER_EPOCHS:-40}
fig6_archs=${FIG6_ARCHS:-I II III IV V VI VII VIII IX}
for f in object properties; do
    [ -f "$data/$f.safetensors" ] || {
        echo "paper-figures: $data/$f.safetensors is missing: run models/train-bundled.sh first" >&2
        exit 1
    }
done
# TACTILE names a prebuilt binary to use instead of building target/release/tactile.
if [ -n "${TACTILE:-}" ]; then
    t=$TACTILE
else
    cargo build --release -p tactile
    t=target/release/tactile
fi
mkdir -p "$work"

echo "== Fig. 6: recognition, nine architectures" >&2
for a in $fig6_archs; do
    if [ ! -f "$work/object-$a.json" ]; then
        "$t" train --protocol paper --arch "$a" --task object --data "$data/object.safetensors" \
            --out "$work/object-$a.safetensors" --lr 1e-3 --standardize joints \
            --epochs 20 --patience 4 --seed 1 --backend "$backend"
        "$t" eval --protocol paper --model "$work/object-$a.safetensors" --data "$data/object.safetensors" \
            --json > "$work/object-$a.json"
    fi
done
all_fig6=yes
for a in I II III IV V VI VII VIII IX; do
    [ -f "$work/object-$a.json" ] || all_fig6=no
done
if [ $all_fig6 = yes ]; then
    "$t" plot compare "$work"/object-{I,II,III,IV,V,VI,VII,VIII,IX}.json --out "$work/fig6.png"
    "$t" plot errors "$work"/object-{I,II,III,IV,V,VI,VII,VIII,IX}.json --out "$work/fig7.png"
fi

echo "== Fig. 9(a), Fig. 11: properties without and with transfer" >&2
for a in I III IV VI VII; do
    if [ ! -f "$work/properties-$a-scratch.json" ]; then
        "$t" train --protocol paper --arch "$a" --task properties --data "$data/properties.safetensors" \
            --out "$work/properties-$a-scratch.safetensors" --lr 1e-3 --standardize joints \
            --epochs "$fig9_epochs" --patience 4 --seed 1 --backend "$backend"
        "$t" eval --protocol paper --model "$work/properties-$a-scratch.safetensors" \
            --data "$data/properties.safetensors" --json > "$work/properties-$a-scratch.json"
    fi
    if [ ! -f "$work/properties-$a-transfer.json" ]; then
        "$t" train --protocol paper --arch "$a" --task properties --data "$data/properties.safetensors" \
            --out "$work/properties-$a-transfer.safetensors" --lr 1e-3 \
            --transfer-from "$work/object-$a.safetensors" \
            --epochs "$fig9_transfer_epochs" --patience 4 --seed 1 --backend "$backend"
        "$t" eval --protocol paper --model "$work/properties-$a-transfer.safetensors" \
            --data "$data/properties.safetensors" --json > "$work/properties-$a-transfer.json"
    fi
done

fig9=()
for a in I III IV VI VII; do
    fig9+=("$work/properties-$a-scratch.json" "$work/properties-$a-transfer.json")
done
"$t" plot compare "${fig9[@]}" --out "$work/fig9a.png" \
    --title "Property recognition without (scratch) and with transfer (synthetic)"

python3 - "$work" <<'EOF'
import json, sys
work = sys.argv[1]
def load(name):
    with open(f"{work}/{name}.json") as f:
        return json.load(f)
def draws(e):
    d = e["draws"]
    return f"{d['mean_percent']:6.2f} / {d['variance_percent2']:.2f}"
import os
print("Fig. 6 (synthetic): architecture, mean / variance (%) over 10 draws of 1500 test samples")
for a in "I II III IV V VI VII VIII IX".split():
    if os.path.exists(f"{work}/object-{a}.json"):
        print(f"  {a:>4}  {draws(load(f'object-{a}'))}")
print("Fig. 9(a) (synthetic): architecture, no transfer / with transfer, mean / variance (%)")
for a in "I III IV VI VII".split():
    print(f"  {a:>4}  {draws(load(f'properties-{a}-scratch'))}"
          f"    {draws(load(f'properties-{a}-transfer'))}")
print("Fig. 11 (synthetic): ROC AUC per label, with transfer")
labels = [l["label"] for l in load("properties-IV-transfer")["per_label"]]
print("  arch  " + " ".join(f"{l[:14]:>14}" for l in labels))
for a in "I III IV VI VII".split():
    aucs = [l["auc"] for l in load(f"properties-{a}-transfer")["per_label"]]
    print(f"  {a:>4}  " + " ".join(f"{x:14.3f}" if x is not None else f"{'-':>14}" for x in aucs))
EOF
