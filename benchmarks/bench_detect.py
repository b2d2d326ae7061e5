"""Detector accuracy (COCO AP via pycocotools) on the shared detection sets, whole frame vs sliced, and speed.

    python benchmarks/bench_detect.py --split val                 # choose settings here
    python benchmarks/bench_detect.py --split test                # report once
    python benchmarks/bench_detect.py --speed-only --threads 2    # 1280x720 ms per frame, torch vs onnxruntime

Accuracy: for each set (ICG persons, cats_cars, sar_beaches, AeroScapes mask boxes) the detector runs on every
image of the split, once on the whole frame (long side resized to the model's input size) and once with
native-resolution slices (`--slice`, `--overlap`) merged with the whole frame; AP@50 per class and by COCO
object size (small < 32^2 px, medium < 96^2, large). Speed: each backend in its own child process, so that its
peak resident memory is its own; median of `--repeats` calls after 3 warm-ups on a 1280x720 frame (an
AeroScapes photo when the data is there, else noise). Goals (issue 17): ICG persons AP@50 >= 0.85, cats_cars
>= 0.90, sar_beaches >= 0.5; 1280x720 whole frame <= 80 ms with onnxruntime on the 2-core CPU.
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

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data"))
SETS = {"semantic_drone": "semantic_drone", "cats_cars": "detection/cats_cars",
        "sar_beaches": "detection/sar_beaches", "aeroscapes": "aeroscapes"}
GOALS = {"semantic_drone": ("person", 0.85), "cats_cars": ("vehicle", 0.90), "sar_beaches": ("person", 0.50)}


def speed_child(args) -> dict:
    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    from safeland.dynamic.detect import Detector

    frames = sorted((DATA / "aeroscapes" / "images").glob("*.jpg"))
    if frames:
        from safeland.io import read_image

        rgb = read_image(frames[0])
    else:
        rgb = np.random.default_rng(0).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    det = Detector.load(args.model, backend=args.backend, threads=args.threads)
    out = {"backend": args.backend, "frame": f"{rgb.shape[1]}x{rgb.shape[0]}", "input_px": det.input_px}
    for label, slice_px in (("whole_frame", None), (f"sliced_{args.slice}", args.slice)):
        for _ in range(3):
            det.detect(rgb, slice_px=slice_px, overlap=args.overlap)
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            det.detect(rgb, slice_px=slice_px, overlap=args.overlap)
            times.append((time.perf_counter() - t) * 1000)
        out[label] = {"median_ms": round(statistics.median(times), 1), "min_ms": round(min(times), 1)}
    out["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    return out


def model_facts(model: str) -> dict:
    from safeland.dynamic.detect.detector import DEFAULT_DETECTOR
    from safeland.models import load_model

    path = DEFAULT_DETECTOR if model == "default" else Path(model)
    net = load_model(path)
    return {"file_mb": round(path.stat().st_size / 1e6, 2), "parameters_m": round(sum(p.numel() for p in net.parameters()) / 1e6, 2)}


def accuracy(args) -> dict:
    from safeland.dynamic.detect import Detector
    from safeland.training.datasets.detection import shared_detection_samples
    from safeland.dynamic.detect.evaluate import EVAL_CONF, evaluate_detector

    det = Detector.load(args.model, backend=args.backend, threads=args.threads, conf=EVAL_CONF)
    out = {}
    for name, rel in SETS.items():
        root = DATA / rel
        if not root.is_dir():
            print(f"skip {name}: {root} not found", file=sys.stderr)
            continue
        samples = shared_detection_samples(name, root, args.split)
        out[name] = {"whole": evaluate_detector(det, samples),
                     "sliced": evaluate_detector(det, samples, slice_px=args.slice, overlap=args.overlap)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="default")
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--slice", type=int, default=640)
    ap.add_argument("--overlap", type=float, default=0.2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--backend", default="torch", choices=("torch", "onnx"))
    ap.add_argument("--speed-only", action="store_true")
    ap.add_argument("--json", default=None, help="also write every figure to this JSON file")
    ap.add_argument("--_child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._child:
        print(json.dumps(speed_child(args)))
        return 0
    report = {"model": args.model, "facts": model_facts(args.model)}
    print(f"model {args.model}: {report['facts']['file_mb']} MB, {report['facts']['parameters_m']} M parameters")
    if not args.speed_only:
        if not DATA.is_dir():
            print(f"no shared data at {DATA}; accuracy skipped (set SAFELAND_DATA)")
        else:
            acc = accuracy(args)
            report["accuracy"] = acc
            print(f"\naccuracy on the {args.split} splits (AP@50; sliced = whole frame + {args.slice} px slices, "
                  f"overlap {args.overlap})")
            print(f"{'set':>15} {'class':>12} {'boxes':>6} {'whole':>7} {'sliced':>7}   {'small/medium/large (whole -> sliced)'}  ms/img")
            for name, r in acc.items():
                for cls, c in r["whole"]["per_class"].items():
                    s = r["sliced"]["per_class"][cls]
                    goal = GOALS.get(name)
                    mark = f"  goal {goal[1]}" if goal and goal[0] == cls else ""
                    sizes = " ".join(f"{r['whole']['ap50_by_size'][k]:.2f}->{r['sliced']['ap50_by_size'][k]:.2f}"
                                     for k in ("small", "medium", "large") if r["whole"]["ap50_by_size"][k] == r["whole"]["ap50_by_size"][k])
                    print(f"{name:>15} {cls:>12} {c['n_boxes']:6d} {c['ap50']:7.3f} {s['ap50']:7.3f}   {sizes:<36} "
                          f"{r['whole']['ms_per_image']:.0f}/{r['sliced']['ms_per_image']:.0f}{mark}")
    print(f"\nspeed, 1280x720 frame, {args.threads} threads (median of {args.repeats})")
    report["speed"] = []
    for backend in ("torch", "onnx"):
        cmd = [sys.executable, __file__, "--_child", "--model", args.model, "--backend", backend, "--threads",
               str(args.threads), "--repeats", str(args.repeats), "--slice", str(args.slice), "--overlap", str(args.overlap)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode:
            print(f"{backend}: failed: {res.stderr.strip().splitlines()[-1] if res.stderr else res.returncode}")
            continue
        r = json.loads(res.stdout.strip().splitlines()[-1])
        report["speed"].append(r)
        sl = r[f"sliced_{args.slice}"]
        print(f"{backend:>6}: whole frame ({r['input_px']} px long side) {r['whole_frame']['median_ms']} ms, "
              f"sliced {args.slice} px {sl['median_ms']} ms, peak RSS {r['peak_rss_mb']} MB")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
