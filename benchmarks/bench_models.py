"""Size, speed and memory of every registered model at 512x512 on this CPU.

    python benchmarks/bench_models.py                       # all registry entries, default arguments
    python benchmarks/bench_models.py --models or-slznet --kwargs '{"head_stride": 8}' --size 512
    python benchmarks/bench_models.py --models or-slznet --kwargs '{"head_stride": 8, "pretrained": false}' \
        --encoders lite0,lite1,lite2 --threads 1      # the EfficientNet-Lite encoders compared (docs/models.md)

Per model: parameters, fp16 checkpoint size, torch forward ms (1 and 2 threads, inference mode, batch 1),
onnxruntime ms of the exported `InferenceWrapper` (1 and 2 intra-op threads) when onnx/onnxruntime are
installed, and the peak resident memory of each measuring process (ru_maxrss: includes Python, torch and
onnxruntime themselves). Each measurement runs in its own subprocess so peaks do not mix. Times are the
median and the minimum wall time of `--repeats` runs after 2 warm-up runs, and in brackets the minimum
process CPU time; on a shared, loaded machine the 1-thread CPU time is the best estimate of the model's own
cost (the load average is printed in the header).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path


def _inputs(model, size: int):
    import torch

    g = torch.Generator().manual_seed(0)
    image = torch.rand(1, 3, size, size, generator=g)
    dfi = torch.rand(1, 3, size, size, generator=g) if model.input_mode in ("dfi", "fusion") else None
    return image, dfi


def _build(name: str, kwargs: dict):
    from safeland.models import create_model

    kw = dict(kwargs)
    kw.setdefault("pretrained", False)  # weights do not change the cost; skip reading the ImageNet file
    return create_model(name, **kw).eval()


def _times(fn, repeats: int) -> tuple[float, float, float]:
    """(median wall ms, min wall ms, min process CPU ms) over `repeats` runs after 2 warm-ups.

    CPU time (all threads of this process) is much less sensitive than wall time to other processes
    competing for the cores; with 1 thread it is the best estimate of the unloaded wall time.
    """
    for _ in range(2):
        fn()
    ts, cs = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        ts.append((time.perf_counter() - t0) * 1000.0)
        cs.append((time.process_time() - c0) * 1000.0)
    ts.sort()
    return ts[len(ts) // 2], ts[0], min(cs)


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def child(job: dict) -> dict:
    """Run one measurement (in a subprocess) and return its figures."""
    import torch

    torch.set_num_threads(job["threads"])
    model = _build(job["name"], job["kwargs"])
    image, dfi = _inputs(model, job["size"])
    if job["what"] == "info":
        from safeland.models import save_checkpoint

        with tempfile.TemporaryDirectory() as tmp:
            path = save_checkpoint(Path(tmp) / "m.pt", model, half=True)
            size_mb = path.stat().st_size / 1e6
        return {"params_m": sum(p.numel() for p in model.parameters()) / 1e6, "fp16_mb": size_mb,
                "spec": model.spec}
    if job["what"] == "torch":
        with torch.inference_mode():
            med, best, cpu = _times(lambda: model(image, dfi), job["repeats"])
        return {"median_ms": med, "min_ms": best, "cpu_ms": cpu, "peak_mb": _peak_mb()}
    if job["what"] == "train":
        from safeland.models import create_loss

        model.train()
        params = [p for p in model.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=1e-4)
        loss_fn = create_loss(model.output_kind)
        b, size = 8, job["train_size"]
        g = torch.Generator().manual_seed(0)
        x = torch.rand(b, 3, size, size, generator=g)
        d = torch.rand(b, 3, size, size, generator=g) if model.input_mode != "rgb" else None
        ranks = torch.randint(0, 5, (b, size, size), generator=g)
        batch = {"ranks": ranks, "scores": ranks.float() / 4, "valid": torch.ones_like(ranks, dtype=torch.bool)}

        def step() -> None:
            opt.zero_grad(set_to_none=True)
            loss_fn(model(x, d), batch)[0].backward()
            opt.step()

        med, best, cpu = _times(step, max(2, job["repeats"] // 3))
        return {"median_ms": med, "min_ms": best, "cpu_ms": cpu, "peak_mb": _peak_mb()}
    if job["what"] == "export":
        from safeland.models import InferenceWrapper

        args = (image,) if dfi is None else (image, dfi)
        names = ["image"] if dfi is None else ["image", "dfi"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(InferenceWrapper(model), args, job["path"], dynamo=False, input_names=names,
                              output_names=["score", "ranks", "confidence"])
        return {"inputs": names}
    raise ValueError(job["what"])


def ort_child(job: dict) -> dict:
    """Time an exported model with onnxruntime only (no torch in this process, so the peak is the runtime's)."""
    import numpy as np
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = job["threads"]
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(job["path"], so, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    feed = {i.name: rng.random((1, 3, job["size"], job["size"]), dtype=np.float32) for i in sess.get_inputs()}
    med, best, cpu = _times(lambda: sess.run(None, feed), job["repeats"])
    return {"median_ms": med, "min_ms": best, "cpu_ms": cpu, "peak_mb": _peak_mb()}


def _run_child(job: dict) -> dict:
    proc = subprocess.run([sys.executable, __file__, "--child", json.dumps(job)], capture_output=True, text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="*", default=None, help="registry names (default: all)")
    parser.add_argument("--kwargs", default="{}", help="JSON keyword arguments for create_model")
    parser.add_argument("--size", type=int, default=512, help="square input size in pixels (multiple of 32)")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    parser.add_argument("--no-onnx", action="store_true", help="skip the onnxruntime measurement")
    parser.add_argument("--train", action="store_true",
                        help="also time one AdamW step on a batch of 8 crops of --train-size pixels")
    parser.add_argument("--train-size", type=int, default=256)
    parser.add_argument("--encoders", default=None,
                        help="comma-separated rgb_encoder values: one row per model and encoder (e.g. lite0,lite1)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        job = json.loads(args.child)
        print(json.dumps(ort_child(job) if job["what"] == "ort" else child(job)))
        return 0

    from safeland.models import MODELS

    names = args.models or list(MODELS)
    kwargs = json.loads(args.kwargs)
    threads = [int(t) for t in args.threads.split(",")]
    have_ort = not args.no_onnx
    if have_ort:
        try:
            import onnx  # noqa: F401
            import onnxruntime  # noqa: F401
        except ImportError:
            have_ort = False
    print(f"# {args.size}x{args.size}, batch 1, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f}; ms = median / min wall (min process CPU) of {args.repeats} runs; "
          "peak = ru_maxrss of the measuring process")
    header = ["model", "mode", "params M", "fp16 MB"]
    encoders = args.encoders.split(",") if args.encoders else [None]
    for t in threads:
        header += [f"torch {t}t ms", "peak MB"]
    if args.train:
        for t in threads:
            header += [f"train step 8x{args.train_size}^2 {t}t ms", "peak MB"]
    if have_ort:
        for t in threads:
            header += [f"onnx {t}t ms", "peak MB"]
    print(" | ".join(header))
    for name, enc in [(n, e) for n in names for e in encoders]:
        kw = kwargs if enc is None else {**kwargs, "rgb_encoder": enc}
        base = {"name": name, "kwargs": kw, "size": args.size, "repeats": args.repeats, "threads": 1,
                "train_size": args.train_size}
        label = name if enc is None else f"{name} ({enc})"
        info = _run_child({**base, "what": "info"})
        if "error" in info:
            print(f"{label} | error: {info['error']}")
            continue
        row = [label, str(info["spec"]["kwargs"].get("mode", "rgb")), f"{info['params_m']:.2f}",
               f"{info['fp16_mb']:.1f}"]
        with tempfile.TemporaryDirectory() as tmp:
            path = str(Path(tmp) / "m.onnx")
            kinds = ["torch"] + (["train"] if args.train else [])
            if have_ort:
                exp = _run_child({**base, "what": "export", "path": path})
                if "error" in exp:
                    row += [f"export error: {exp['error'][:60]}"]
                else:
                    kinds.append("ort")
            for what in kinds:
                for t in threads:
                    r = _run_child({**base, "what": what, "threads": t, "path": path})
                    if "error" in r:
                        row += [f"error: {r['error'][:60]}", "-"]
                    else:
                        row += [f"{r['median_ms']:.0f} / {r['min_ms']:.0f} ({r['cpu_ms']:.0f})", f"{r['peak_mb']:.0f}"]
        print(" | ".join(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
