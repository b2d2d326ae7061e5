"""Cue benchmark: time of `safeland.static.cues.dfi` (normals + flatness + inclination) per depth map.

Goal: <= 30 ms for a 512x512 depth map. Inputs: a simulated 512x512 nadir depth map (safeland.sim) and,
when ../shared/data is present, real Mid-Air disparity maps (1024x1024, decoded, and resized to 512x512).
Prints median and best time over repeats, single-threaded OpenCV by default (the 2-core reference box).

Run:  python benchmarks/bench_cues.py [--repeats 30] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.static import cues  # noqa: E402


def timed(fn, repeats: int) -> tuple[float, float]:
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) * 1e3, float(np.min(ts)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (default 1)")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)

    inputs: list[tuple[str, np.ndarray, dict]] = []
    from safeland.sim import render_scene

    frame = render_scene(seed=0, size_px=(512, 512))
    inputs.append(("sim nadir 512x512", frame.depth_m, {"K": frame.camera.K}))
    data = Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data")) / "midair" / "disparity"
    files = sorted(data.glob("*.png"))[:1]
    for p in files:
        d = cues.decode_midair_disparity(p)
        up = cues.up_from_pitch(90)
        inputs.append((f"midair {p.stem} 1024x1024", d, {"hfov_deg": 90.0, "up": up}))
        small = cv2.resize(d, (512, 512), interpolation=cv2.INTER_NEAREST)
        inputs.append((f"midair {p.stem} 512x512", small, {"hfov_deg": 90.0, "up": up}))
    if not files:
        print(f"(Mid-Air not found under {data}; simulated depth only)")

    print(f"cv2 threads: {args.threads}, repeats: {args.repeats}")
    print(f"{'input':<36} {'step':<12} {'median ms':>10} {'best ms':>9}")
    for name, depth, kw in inputs:
        K = kw.get("K")
        hfov = kw.get("hfov_deg")
        up = kw.get("up")
        rows = [
            ("normals", lambda: cues.normals_from_depth(depth, K=K, hfov_deg=hfov, ksize=13)),
            ("flatness", lambda: cues.flatness(depth, ksize=13)),
            ("dfi (all)", lambda: cues.dfi(depth, K=K, hfov_deg=hfov, up=up)),
        ]
        for step, fn in rows:
            med, best = timed(fn, args.repeats)
            print(f"{name:<36} {step:<12} {med:>10.1f} {best:>9.1f}")
    print("goal: dfi <= 30 ms for 512x512")


if __name__ == "__main__":
    main()
