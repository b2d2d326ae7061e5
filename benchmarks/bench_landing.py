"""Landing benchmark helpers: the ground-scale estimate behind the default footprint, and selection speed.

    python benchmarks/bench_landing.py [--data ../shared/data] [--repeat 3]

Prints (1) the median car length in px in the GT masks of Semantic Drone and AeroScapes and the implied
ground sampling distance for a 4.5 m car, (2) `select_sites` wall time on real GT maps (1.5 m footprint at
0.02 m/px, nadir; and a pitched 30-degree camera). The accuracy figures come from `safeland evaluate-landing`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

CAR_LENGTH_M = 4.5


def car_lengths_px(masks: list[np.ndarray], is_car) -> list[float]:
    """Long side (px) of the minimum-area rectangle of every connected car region of >= 2000 px."""
    out = []
    for m in masks:
        n, lab, stats, _ = cv2.connectedComponentsWithStats(is_car(m).astype(np.uint8), connectivity=8)
        for i in range(1, n):
            if stats[i, cv2.CC_STAT_AREA] < 2000:  # cut-off cars at the border and fragments
                continue
            ys, xs = np.nonzero(lab == i)
            (_, _), (w, h), _ = cv2.minAreaRect(np.c_[xs, ys].astype(np.float32))
            out.append(max(w, h))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import torch
    torch.set_num_threads(1)
    from safeland.training.datasets import create_reader
    from safeland.io import read_label_image
    from safeland.labels import to_ranks
    from safeland.landing import LandingSpec, select_sites
    from safeland.types import Camera, SafetyMap

    data = Path(args.data)
    print("| dataset | masks used | cars | median car length px | implied GSD m/px |")
    print("|---|---|---|---|---|")
    sets = {
        "semantic_drone": (6, lambda m: (m == [9, 143, 150]).all(axis=-1)),  # class 'car' colour
        "aeroscapes": (4, lambda m: m == 3),                                 # class id 3 = car
    }
    maps = {}
    for name, (step, is_car) in sets.items():
        reader = create_reader(name, data / name)
        samples = reader.all_samples()[::step]
        lengths = car_lengths_px([read_label_image(s.mask_path) for s in samples], is_car)
        med = float(np.median(lengths)) if lengths else float("nan")
        print(f"| {name} | {len(samples)} | {len(lengths)} | {med:.0f} | {CAR_LENGTH_M / med:.4f} |")
        test = reader.samples("test")[:3]
        maps[name] = [SafetyMap.from_ranks(to_ranks(s.mask_path, reader.default_label_map)) for s in test]

    print()
    print("| dataset | map size | case | select_sites s/map (median) |")
    print("|---|---|---|---|")
    for name, ms in maps.items():
        h, w = ms[0].shape
        # a 1.5 m disc: the library's default 0.5 m aircraft + 0.5 m margin
        cases = {"nadir 1.5 m @ 0.02 m/px": dict(gsd_m=0.02),
                 "pitched 30 deg, 15 m, hfov 70": dict(camera=Camera.from_fov(
                     w, h, 70.0, altitude_m=15.0, pitch_deg=30.0))}
        for case, kw in cases.items():
            times = []
            for _ in range(args.repeat):
                for m in ms:
                    t = time.perf_counter()
                    select_sites(m, LandingSpec(top_k=3, **kw))
                    times.append(time.perf_counter() - t)
            print(f"| {name} | {w}x{h} | {case} | {np.median(times):.3f} |")


if __name__ == "__main__":
    main()
