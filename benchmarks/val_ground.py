"""Choosing a safety model's working ground resolution on validation: mIoU with the photos' ground resolution given.

    python benchmarks/val_ground.py [--model default] [--working 0.02,0.03,0.04,0.05] [--scales 1,0.5,0.25]
                                    [--split val] [--backend onnx]

For each candidate working resolution W (metres per pixel the network's input is resampled to), and for the
model's own record when it has one ("record"), prints the mIoU of AeroScapes and Semantic Drone at each ground
scale F (photos resized by F, so their ground resolution is G / F; G the set's estimate of
benchmarks/ground_resolution.py), beside "none": the same photos without a ground resolution (today's short-side
rule, `Predictor.for_ground_scale`). The W with the best mean over the scales is the one to record.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.ground import ModelGround  # noqa: E402
from safeland.static.predictor import Predictor  # noqa: E402
from safeland.training.evaluate import evaluate  # noqa: E402

DATA = Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data"))
# The sets' ground resolution at 1x (benchmarks/ground_resolution.py: AeroScapes' validation sequence 041007 and
# test sequence 001101 from their people, Semantic Drone from its cars).
GSD_M = {("aeroscapes", "val"): 0.0278, ("aeroscapes", "test"): 0.0111, ("semantic_drone", "val"): 0.0177,
         ("semantic_drone", "test"): 0.0177}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--working", default="0.02,0.03,0.04,0.05")
    ap.add_argument("--scales", default="1,0.5,0.25")
    ap.add_argument("--split", default="val")
    ap.add_argument("--backend", default="onnx")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-baseline", action="store_true", help="leave out the 'none' row")
    args = ap.parse_args()
    base = Predictor.load(args.model, backend=args.backend, threads=args.threads)
    scales = [float(s) for s in args.scales.split(",")]
    candidates = {} if args.no_baseline else {"none": None}
    if base.ground is not None:
        candidates["record"] = base.ground
    for w in args.working.split(","):
        if w:
            candidates[f"{float(w):.3f}"] = ModelGround(float(w), (float(w), float(w)), 5.0)
    print("| working m/px | " + " | ".join(f"{d} {f:g}x" for d in ("aeroscapes", "semantic_drone") for f in scales)
          + " | mean |")
    print("|---" * (2 * len(scales) + 2) + "|")
    for label, ground in candidates.items():
        base.ground = ground
        row = []
        for dataset in ("aeroscapes", "semantic_drone"):
            for f in scales:
                r = evaluate(predictor=base, dataset=dataset, root=DATA / dataset, split=args.split, progress=False,
                             ground_scale=f, gsd_m=None if ground is None else GSD_M[(dataset, args.split)])
                row.append(r["miou"])
        print(f"| {label} | " + " | ".join(f"{m:.3f}" for m in row) + f" | {sum(row) / len(row):.3f} |", flush=True)


if __name__ == "__main__":
    main()
