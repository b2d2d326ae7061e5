"""Choosing the detector's working ground resolution on validation: AP@50 with the frames' ground resolution given.

    python benchmarks/val_detect_ground.py [--model default] [--working 0.02,0.03,0.04,0.05] [--scales 1,0.5,2]
                                           [--split val] [--backend onnx] [--max-images 40]

For each candidate working resolution W, and for the model's own record ("record"), the frames of ICG persons,
cats_cars and sar_beaches are resized by each ground scale F (ground resolution G / F; G the set's estimate of
benchmarks/ground_resolution.py), detected with `Detector.detect(..., gsd_m=G / F)` and scored with pycocotools;
"none" detects the same frames with the defaults (whole frame) and "sliced" with 640 px native slices, neither
knowing the ground resolution.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.dynamic.detect import Detector  # noqa: E402
from safeland.dynamic.detect.evaluate import EVAL_CONF, coco_ground_truth, coco_scores, detections_to_coco  # noqa: E402
from safeland.ground import ModelGround  # noqa: E402
from safeland.io import read_image  # noqa: E402
from safeland.training.datasets.detection import shared_detection_samples  # noqa: E402

DATA = Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data"))
# set -> (folder, class scored, ground resolution at 1x from benchmarks/ground_resolution.py)
SETS = {"semantic_drone": ("semantic_drone", "person", 0.0177), "cats_cars": ("detection/cats_cars", "vehicle", 0.0479),
        "sar_beaches": ("detection/sar_beaches", "person", 0.0200)}


def scaled(samples, f: float):
    out = []
    for s in samples:
        c = copy.copy(s)
        c.boxes = np.asarray(s.boxes, np.float32) * f
        if s.width:
            c.width, c.height = max(8, round(s.width * f)), max(8, round(s.height * f))
        out.append(c)
    return out


def ap50(det: Detector, samples, f: float, cls: str, **kw) -> float:
    gt_samples = scaled(samples, f)
    results = []
    for i, (s, g) in enumerate(zip(samples, gt_samples), 1):
        rgb = read_image(s.image_path)
        if f != 1.0:
            rgb = cv2.resize(rgb, (g.width or max(8, round(rgb.shape[1] * f)), g.height or max(8, round(rgb.shape[0] * f))),
                             interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
        results.extend(detections_to_coco(det.detect(rgb, conf=EVAL_CONF, **kw), i))
    scores = coco_scores(coco_ground_truth(gt_samples, det.classes), results, det.classes)
    return scores["per_class"][cls]["ap50"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--working", default="0.02,0.03,0.04,0.05")
    ap.add_argument("--scales", default="1,0.5,2")
    ap.add_argument("--split", default="val")
    ap.add_argument("--backend", default="onnx")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-images", type=int, default=40)
    ap.add_argument("--no-baseline", action="store_true", help="leave out the 'none' and 'sliced' rows")
    args = ap.parse_args()
    det = Detector.load(args.model, backend=args.backend, threads=args.threads, conf=EVAL_CONF)
    scales = [float(s) for s in args.scales.split(",")]
    data = {n: shared_detection_samples(n, DATA / rel, args.split)[: args.max_images] for n, (rel, _, _) in SETS.items()}
    rows = {} if args.no_baseline else {"none": (None, {}), "sliced": (None, {"slice_px": 640})}
    if det.ground is not None:
        rows["record"] = (det.ground, None)
    for w in filter(None, args.working.split(",")):
        rows[f"{float(w):.3f}"] = (ModelGround(float(w), (float(w), float(w)), 5.0), None)
    print("| working m/px | " + " | ".join(f"{n} {f:g}x" for n in SETS for f in scales) + " | mean |")
    print("|---" * (len(SETS) * len(scales) + 2) + "|")
    for label, (ground, kw) in rows.items():
        det.ground = ground
        row = []
        for name, (_, cls, gsd) in SETS.items():
            for f in scales:
                row.append(ap50(det, data[name], f, cls, **(kw if kw is not None else {"gsd_m": gsd / f})))
        print(f"| {label} | " + " | ".join(f"{a:.3f}" for a in row) + f" | {np.mean(row):.3f} |", flush=True)


if __name__ == "__main__":
    main()
