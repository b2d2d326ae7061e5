"""Simulator benchmark: world generation and per-frame ray-casting time.

Goal: <= 100 ms to render one 512x512 frame (rgb, class ids, ranks, depth, normals, instances). Prints the
median and best render time for nadir and pitched cameras, the one-off world generation time (cached per
seed afterwards), and the time per frame of a 512x512 dynamic sequence (agents + boxes + homographies).

Run:  python benchmarks/bench_sim.py [--repeats 10] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.sim import generate_scene, make_camera, render_view, simulate_sequence  # noqa: E402
from safeland.sim import world as W  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (default 1)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)

    print(f"cv2 threads: {args.threads}, repeats: {args.repeats}")
    gen = []
    for seed in args.seeds:
        t0 = time.perf_counter()
        W._generate_scene_cached.__wrapped__(seed, 80.0, 0.1)
        gen.append(time.perf_counter() - t0)
    print(f"world generation (160 x 160 m at 0.1 m): median {np.median(gen):.2f} s over seeds {args.seeds}")

    print(f"{'view':<34} {'median ms':>10} {'best ms':>9}")
    for pitch in (0.0, 30.0, 60.0):
        cam = make_camera((512, 512), None, 30.0, pitch, 60.0)
        ts = []
        for seed in args.seeds:
            scene = generate_scene(seed)
            render_view(scene, cam, noise_seed=seed)  # warm-up
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                render_view(scene, cam, noise_seed=seed)
                ts.append(time.perf_counter() - t0)
        print(f"{f'512x512 frame, pitch {pitch:.0f} deg':<34} {np.median(ts) * 1e3:>10.1f} {np.min(ts) * 1e3:>9.1f}")

    n = 10
    simulate_sequence(seed=args.seeds[0], n_frames=2, fps=10.0, size_px=(64, 64))  # warm-up: scipy/tqdm imports
    t0 = time.perf_counter()
    simulate_sequence(seed=args.seeds[0], n_frames=n, fps=10.0, size_px=(512, 512))
    per = (time.perf_counter() - t0) / n
    print(f"{'sequence 512x512, 12 agents':<34} {per * 1e3:>10.1f} {'':>9}  (per frame incl. boxes, homographies)")
    print("goal: <= 100 ms per 512x512 frame")


if __name__ == "__main__":
    main()
