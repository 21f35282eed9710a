#!/usr/bin/env bash
# The project's batch-1 forward and training beside ONNX Runtime and PyTorch, on one model
# file, one thread each, interleaved in one run (docs/performance.md). Not run by CI.
#
#   launch-scripts/bench-compare.sh [MODEL.safetensors] [--rounds 7] [--iters 3000] [--json OUT]
#
# Makes target/bench-venv (PyPI torch, onnxruntime, onnx, onnxscript, numpy, safetensors) on
# first use, builds the release binary, then runs launch-scripts/bench_compare.py, which
# checks that the three agree within 1e-4 on 1 000 frames and ends with the lines
# `ratio project/onnxruntime X` and `ratio project/pytorch Y` (batch-1 p50 over p50).
set -euo pipefail
cd "$(dirname "$0")/.."
model=models/ms-cnn-iv-object.safetensors
if [[ $# -gt 0 && $1 != --* ]]; then
    model=$1
    shift
fi
venv=target/bench-venv
if ! "$venv/bin/python" -c "import torch, onnxruntime, onnx, onnxscript, safetensors" 2>/dev/null; then
    python3 -m venv "$venv"
    # PyPI's Linux torch wheel is the CUDA build: it pulls the nvidia-* packages (several GB)
    # and runs on the CPU without a GPU.
    "$venv/bin/pip" install -q torch onnxruntime onnx onnxscript numpy safetensors
fi
cargo build --release -p tactile
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 RAYON_NUM_THREADS=1
exec "$venv/bin/python" launch-scripts/bench_compare.py --tactile target/release/tactile \
    --model "$model" "$@"
