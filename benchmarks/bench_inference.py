"""Inference speed and memory of a safety model on a 512x512 image: PyTorch vs onnxruntime.

    python benchmarks/bench_inference.py                      # the shipped default model, 2 threads
    python benchmarks/bench_inference.py --model runs/default/best.pt --threads 2 --repeats 20

Each backend runs in its own child process so that its peak resident memory (ru_maxrss) is its own. The
timed call is `Predictor.predict` on a 512x512 RGB uint8 image at native resolution (resize_short_px=None,
so the network sees 512x512 in one pass); the median of `--repeats` calls after 3 warm-ups is reported, and
the same for the default working resolution (the model's training short side). Goals (issue 3): <= 100 ms
with onnxruntime, <= 1 GB peak memory.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path


def child(args) -> dict:
    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    from safeland.static.predictor import Predictor

    rgb = np.random.default_rng(0).integers(0, 256, (512, 512, 3), dtype=np.uint8)
    out = {}
    for label, resize in (("native_512", None), ("working_res", "auto")):
        pred = Predictor.load(args.model, backend=args.backend, threads=args.threads, resize_short_px=resize)
        for _ in range(3):
            pred.predict(rgb)
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            pred.predict(rgb)
            times.append((time.perf_counter() - t) * 1000)
        out[label] = {"median_ms": statistics.median(times), "min_ms": min(times),
                      "net_input": "512x512" if resize is None else f"short side {pred.resize_short_px}"}
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--backend", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return 0

    from safeland.models import load_model, read_checkpoint

    ckpt = read_checkpoint(args.model)
    model = load_model(args.model)
    n_params = sum(p.numel() for p in model.parameters())
    size_mb = Path(ckpt["path"]).stat().st_size / 1e6
    print(f"model {ckpt['path']}: {ckpt['spec']['name']} ({model.input_mode}), {n_params / 1e6:.2f} M parameters, "
          f"file {size_mb:.1f} MB ({ckpt.get('dtype', 'float32')})")
    print(f"threads {args.threads}, repeats {args.repeats}, cpu count {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{'backend':<12}{'512x512 ms (median/min)':>26}{'working-res ms':>18}{'peak RSS MB':>14}")
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    for backend in ("torch", "onnx"):
        proc = subprocess.run([sys.executable, __file__, "--child", "--backend", backend, "--model", args.model,
                               "--threads", str(args.threads), "--repeats", str(args.repeats)],
                              capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            print(f"{backend:<12} failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr else proc.returncode}")
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        n, w = r["native_512"], r["working_res"]
        print(f"{backend:<12}{n['median_ms']:>14.1f} / {n['min_ms']:<9.1f}{w['median_ms']:>16.1f}  "
              f"{r['peak_rss_mb']:>12.0f}   ({w['net_input']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
