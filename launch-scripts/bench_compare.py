"""The project's batch-1 forward beside ONNX Runtime and PyTorch on the same model file.

Run through launch-scripts/bench-compare.sh (it makes the venv and builds the binary). Steps:

1. `tactile bench plan` describes the model's architecture (regions, the input cells of each,
   filter sizes); this script builds the same network in PyTorch from that description and
   the tensors of the safetensors file: per layer one gather (im2col of every region, zero
   padding read from an extra zero column) and one batched matmul over the regions, then FC1
   and the output layer -- the formulation of the project's candle graph.
2. 1 000 frames (the demo recording's frames through `tactile frames`, then seeded random
   ones) go through PyTorch, the project (`tactile bench predict`, fast and candle paths)
   and ONNX Runtime (the PyTorch model exported to ONNX); every pair must agree within
   1e-4 (max abs difference of the probabilities), or the script exits 1.
3. Batch-1 latency, one thread, interleaved: each round times the project (a `tactile bench
   latency` process), ONNX Runtime and PyTorch in turn, the order rotating; the figure of
   each is the median over rounds of the round's p50.
4. Training samples/s (Adam, batch 100, the same network, random frames): `tactile bench
   train` and a PyTorch loop, interleaved.

Output: one line per figure, then `ratio project/onnxruntime X` and
`ratio project/pytorch Y` (batch-1 p50 over p50). `--json FILE` also writes them as JSON.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import onnxruntime as ort
import torch
from safetensors.numpy import load_file

torch.set_num_threads(1)
torch.set_num_interop_threads(1)


def tactile(binary, *args, capture=True):
    r = subprocess.run([binary, *args], check=True, capture_output=capture, text=True)
    return r.stdout


class MsCnn(torch.nn.Module):
    """The MS-CNN of one `tactile bench plan` description."""

    def __init__(self, plan, tensors, trainable=False):
        super().__init__()
        self.plan = plan
        self.map_len = plan["map_len"]
        self.plane_len = plan["plane_len"]
        self.channels = plan["map_channels"]
        self.softmax = plan["output"] == "softmax"
        t = lambda name: torch.from_numpy(np.ascontiguousarray(tensors[name], dtype=np.float32))
        param = lambda v: torch.nn.Parameter(v, requires_grad=trainable)
        self.standardize = plan["standardize"]
        if self.standardize:
            self.register_buffer("shift", t("input.shift").reshape(1, -1))
            self.register_buffer("scale", t("input.scale").reshape(1, -1))
        self.gathers = []
        self.weights = torch.nn.ParameterList()
        self.biases = torch.nn.ParameterList()
        src_len = self.plane_len * self.channels
        for li, conv in enumerate(plan["convs"]):
            ic, oc = conv["in_channels"], conv["out_channels"]
            regions = conv["regions"]
            kmax = max(r["fh"] * r["fw"] for r in regions) * ic
            cells = regions[0]["out_h"] * regions[0]["out_w"]
            idx = np.full((len(regions), cells, kmax), src_len, dtype=np.int64)
            w = np.zeros((len(regions), kmax, oc), dtype=np.float32)
            b = np.zeros((len(regions), 1, oc), dtype=np.float32)
            for ri, r in enumerate(regions):
                name = f"{conv['prefix']}.{r['name']}"
                wr = tensors[f"{name}.weight"]  # (out, in, fh, fw)
                b[ri, 0] = tensors[f"{name}.bias"]
                for t_ in range(r["fh"] * r["fw"]):
                    ky, kx = divmod(t_, r["fw"])
                    w[ri, t_ * ic:(t_ + 1) * ic, :] = wr[:, :, ky, kx].T
                for oy in range(r["out_h"]):
                    for ox in range(r["out_w"]):
                        for t_ in range(r["fh"] * r["fw"]):
                            ky, kx = divmod(t_, r["fw"])
                            cell = r["cells"][(oy + ky) * r["in_w"] + ox + kx]
                            if cell is None:
                                continue
                            s, y, x = cell
                            if li == 0:
                                p = plan["input"][s]
                                c = (p["row"] + y) * plan["map_cols"] + p["col"] + x
                            else:
                                prev = plan["convs"][li - 1]
                                pr = prev["regions"][s]
                                prev_cells = pr["out_h"] * pr["out_w"]
                                c = s * prev_cells + y * pr["out_w"] + x
                            for i in range(ic):
                                idx[ri, oy * r["out_w"] + ox, t_ * ic + i] = c * ic + i
            self.register_buffer(f"idx{li}", torch.from_numpy(idx.reshape(-1)))
            self.gathers.append((len(regions), cells, kmax, oc))
            self.weights.append(param(torch.from_numpy(w)))
            self.biases.append(param(torch.from_numpy(b)))
            src_len = len(regions) * cells * oc
        self.fc1_w = param(t("fc1.weight"))
        self.fc1_b = param(t("fc1.bias"))
        self.out_w = param(t("out.weight"))
        self.out_b = param(t("out.bias"))

    def logits(self, x):
        batch = x.shape[0]
        if self.standardize:
            x = (x - self.shift) * self.scale
        # Channel-major hand map -> channel-last cells.
        h = x[:, : self.map_len].reshape(batch, self.channels, self.plane_len)
        h = h.transpose(1, 2).reshape(batch, self.plane_len * self.channels)
        for li, (regions, cells, kmax, oc) in enumerate(self.gathers):
            padded = torch.cat([h, torch.zeros(batch, 1, dtype=h.dtype)], dim=1)
            cols = torch.index_select(padded, 1, getattr(self, f"idx{li}"))
            cols = cols.reshape(batch, regions, cells, kmax)
            y = torch.relu(torch.matmul(cols, self.weights[li]) + self.biases[li])
            h = y.reshape(batch, regions * cells * oc)
        feats = torch.cat([h, x[:, self.map_len:]], dim=1)
        hidden = torch.relu(torch.nn.functional.linear(feats, self.fc1_w, self.fc1_b))
        return torch.nn.functional.linear(hidden, self.out_w, self.out_b)

    def forward(self, x):
        z = self.logits(x)
        return torch.softmax(z, dim=1) if self.softmax else torch.sigmoid(z)


def demo_frames(binary, recording, limit):
    frames = []
    if not os.path.isdir(recording):
        return frames
    for entry in sorted(os.listdir(recording)):
        bag = os.path.join(recording, entry)
        if not (os.path.isdir(bag) or bag.endswith(".mcap")):
            continue
        out = subprocess.run([binary, "frames", bag], check=True, capture_output=True, text=True)
        for line in out.stdout.splitlines():
            frames.append(json.loads(line)["frame"])
            if len(frames) >= limit:
                return frames
    return frames


def percentile(values, q):
    s = sorted(values)
    return s[max(0, min(len(s) - 1, int(np.ceil(len(s) * q)) - 1))]


def time_calls(fn, frames, iters, warmup=200):
    n = len(frames)
    for i in range(warmup):
        fn(frames[i % n])
    us = []
    clock = time.perf_counter_ns
    for i in range(iters):
        f = frames[i % n]
        t0 = clock()
        fn(f)
        us.append((clock() - t0) / 1e3)
    return percentile(us, 0.5), percentile(us, 0.99)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tactile", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--recording", default="models/demo")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--iters", type=int, default=3000)
    ap.add_argument("--train-rounds", type=int, default=2)
    ap.add_argument("--json", dest="json_out")
    args = ap.parse_args()

    work = tempfile.mkdtemp(prefix="bench-compare-")
    plan = json.loads(tactile(args.tactile, "bench", "plan", "--model", args.model))
    tensors = load_file(args.model)
    net = MsCnn(plan, tensors).eval()
    frame_len = plan["frame_len"]

    # 1 000 frames: the demo's, then seeded random ones.
    frames = demo_frames(args.tactile, args.recording, 1000)
    rng = np.random.default_rng(1)
    extra = 1000 - len(frames)
    x = np.concatenate(
        [np.asarray(frames, dtype=np.float32).reshape(-1, frame_len),
         (rng.random((extra, frame_len)) * 0.6).astype(np.float32)]
    )
    demo_count = len(frames)
    frames_path = os.path.join(work, "frames.f32")
    x.astype("<f4").tofile(frames_path)

    with torch.inference_mode():
        want = net(torch.from_numpy(x)).numpy()
    outputs = want.shape[1]
    got = {}
    for backend in ["fast", "candle"]:
        out = os.path.join(work, f"{backend}.f32")
        tactile(args.tactile, "bench", "predict", "--model", args.model, "--backend", backend,
                "--frames", frames_path, "--out", out)
        got[f"project-{backend}"] = np.fromfile(out, dtype="<f4").reshape(-1, outputs)

    onnx_path = os.path.join(work, "model.onnx")
    example = torch.from_numpy(x[:1])
    try:
        torch.onnx.export(net, (example,), onnx_path, input_names=["frame"],
                          output_names=["probabilities"], dynamo=False)
    except Exception as e:  # the TorchScript exporter may be gone; the dynamo one needs onnxscript
        print(f"legacy ONNX export failed ({e}); using the dynamo exporter", file=sys.stderr)
        torch.onnx.export(net, (example,), onnx_path, input_names=["frame"],
                          output_names=["probabilities"], dynamo=True)
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(onnx_path, so, providers=["CPUExecutionProvider"])
    ort_out = np.concatenate([sess.run(None, {"frame": x[i:i + 1]})[0] for i in range(len(x))])
    got["onnxruntime"] = ort_out

    agree = True
    print(f"outputs on {len(x)} frames ({demo_count} from {args.recording}, the rest random), "
          f"max abs difference against PyTorch:")
    diffs = {}
    for name, v in got.items():
        d = float(np.max(np.abs(v - want)))
        diffs[name] = d
        ok = d <= 1e-4
        agree &= ok
        print(f"  {name:<16} {d:.2e} {'ok' if ok else 'FAIL (> 1e-4)'}")
    if not agree:
        sys.exit(1)

    # Batch-1 latency, interleaved.
    torch_frames = [torch.from_numpy(x[i:i + 1].copy()) for i in range(64)]
    np_frames = [x[i:i + 1].copy() for i in range(64)]
    binding = sess.io_binding()
    in_buf = np.zeros((1, frame_len), dtype=np.float32)
    binding.bind_cpu_input("frame", in_buf)
    binding.bind_output("probabilities")

    def ort_run(f):
        sess.run(None, {"frame": f})

    def ort_bound_run(f):
        # Preallocated input buffer bound once: less Python overhead per call than run().
        np.copyto(in_buf, f)
        sess.run_with_iobinding(binding)

    def torch_run(f):
        with torch.inference_mode():
            net(f)

    def project_run():
        out = tactile(args.tactile, "bench", "latency", "--model", args.model, "--backend",
                      "fast", "--iters", str(args.iters), "--frames", frames_path, "--json")
        r = json.loads(out)
        return r["p50_us"], r["p99_us"]

    results = {"project": [], "onnxruntime": [], "pytorch": []}
    ort_variants = {"run": [], "iobinding": []}

    def ort_best():
        # Both ways of calling ONNX Runtime from Python; the faster one counts.
        a = time_calls(ort_run, np_frames, args.iters)
        b = time_calls(ort_bound_run, np_frames, args.iters)
        ort_variants["run"].append(a[0])
        ort_variants["iobinding"].append(b[0])
        return min(a, b)

    runners = [
        ("project", project_run),
        ("onnxruntime", ort_best),
        ("pytorch", lambda: time_calls(torch_run, torch_frames, args.iters)),
    ]
    for r in range(args.rounds):
        order = runners[r % 3:] + runners[:r % 3]
        for name, fn in order:
            results[name].append(fn())
    summary = {}
    print(f"batch-1 latency, one thread, {args.rounds} interleaved rounds of {args.iters} "
          f"calls (median over rounds of each round's p50; p99 likewise):")
    for name, v in results.items():
        p50 = statistics.median(a for a, _ in v)
        p99 = statistics.median(b for _, b in v)
        summary[name] = {"p50_us": p50, "p99_us": p99, "rounds_p50_us": [a for a, _ in v]}
        print(f"  {name:<12} p50 {p50:8.1f} us   p99 {p99:8.1f} us")
    print("  (onnxruntime: the faster of session.run, p50 {:.1f} us, and run_with_iobinding, "
          "p50 {:.1f} us, in each round)".format(statistics.median(ort_variants["run"]),
                                                 statistics.median(ort_variants["iobinding"])))
    summary["onnxruntime_variants_p50_us"] = {k: statistics.median(v) for k, v in ort_variants.items()}

    # Training samples/s, interleaved.
    # "project" is the default training step; "project-candle" is candle's autograd, the
    # project's other backend (`--backend candle`), for reference.
    train = {"project": [], "project-candle": [], "pytorch": []}
    for _ in range(args.train_rounds):
        for name, backend in (("project", "fast"), ("project-candle", "candle")):
            out = tactile(args.tactile, "bench", "train", "--arch", plan["arch"], "--samples",
                          "3000", "--epochs", "2", "--threads", "1", "--backend", backend,
                          "--json")
            train[name].append(json.loads(out)["samples_per_s_median"])
        train["pytorch"].append(torch_train_samples_per_s(plan, tensors, 3000, 2))
    print("training, batch 100, Adam, one thread (samples/s, median over rounds):")
    for name, v in train.items():
        summary[f"train_{name}"] = statistics.median(v)
        print(f"  {name:<15} {statistics.median(v):8.0f}")

    r_ort = summary["project"]["p50_us"] / summary["onnxruntime"]["p50_us"]
    r_pt = summary["project"]["p50_us"] / summary["pytorch"]["p50_us"]
    r_train = summary["train_project"] / summary["train_pytorch"]
    summary["max_abs_difference"] = diffs
    summary["ratios"] = {"project/onnxruntime": r_ort, "project/pytorch": r_pt,
                         "train project/pytorch": r_train}
    summary["versions"] = {"torch": torch.__version__, "onnxruntime": ort.__version__}
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump(summary, f, indent=2)
    print(f"versions: torch {torch.__version__}, onnxruntime {ort.__version__}")
    print(f"ratio train project/pytorch {r_train:.2f}")
    print(f"ratio project/onnxruntime {r_ort:.3f}")
    print(f"ratio project/pytorch {r_pt:.3f}")


def torch_train_samples_per_s(plan, tensors, samples, epochs):
    """Adam, batch 100, cross-entropy (object) or BCE (properties) on random frames, the
    same split as `tactile bench train` (five sixths train, the rest held out each epoch)."""
    torch.manual_seed(1)
    # Fresh weights of the same shapes: speed does not depend on the values.
    net = MsCnn(plan, tensors, trainable=True).train()
    rng = np.random.default_rng(1)
    x = torch.from_numpy((rng.random((samples, plan["frame_len"])) * 0.6).astype(np.float32))
    outputs = plan["outputs"]
    train_idx = np.array([i for i in range(samples) if i % 6 != 5])
    held_idx = np.array([i for i in range(samples) if i % 6 == 5])
    if plan["output"] == "softmax":
        y = torch.from_numpy(np.arange(samples) % outputs)
        loss_fn = torch.nn.CrossEntropyLoss()
    else:
        y = torch.from_numpy((rng.random((samples, outputs)) > 0.5).astype(np.float32))
        loss_fn = torch.nn.BCEWithLogitsLoss()
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=1e-4)
    rates = []
    for _ in range(epochs):
        t0 = time.perf_counter()
        perm = rng.permutation(train_idx)
        for s in range(0, len(perm), 100):
            b = torch.from_numpy(perm[s:s + 100])
            opt.zero_grad()
            loss = loss_fn(net.logits(x[b]), y[b])
            loss.backward()
            opt.step()
        # Like the project's figure: the training loop only, not the held-out pass.
        rates.append(len(train_idx) / (time.perf_counter() - t0))
        with torch.no_grad():
            for s in range(0, len(held_idx), 500):
                b = torch.from_numpy(held_idx[s:s + 500])
                loss_fn(net.logits(x[b]), y[b])
    return statistics.median(rates)


if __name__ == "__main__":
    main()
