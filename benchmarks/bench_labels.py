"""Label conversion speed: class mask -> ranks / scores, 1280x720 (goal: <= 5 ms per id or RGB mask),
and the cost of one SafetyDataset item (1500x1000 ICG image + RGB mask, decoded and resized with OpenCV).

Run: python benchmarks/bench_labels.py [--repeats N]
Uses a real AeroScapes mask (ids) and a real Semantic Drone mask (RGB) resized to 1280x720 when the shared
data is present, else synthetic masks with the same class sets.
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

from safeland.labels import get_label_map, to_ranks, to_scores  # noqa: E402

DATA = Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data"))
W_PX, H_PX = 1280, 720


def _masks() -> tuple[np.ndarray, np.ndarray, str]:
    aero = DATA / "aeroscapes" / "masks" / "040001_001.png"
    icg = DATA / "semantic_drone" / "label_images" / "000.png"
    if aero.is_file() and icg.is_file():
        from safeland.io import read_label_image
        ids = read_label_image(aero)
        rgb = cv2.resize(read_label_image(icg), (W_PX, H_PX), interpolation=cv2.INTER_NEAREST)
        return ids, rgb, "real (AeroScapes 040001_001 ids, Semantic Drone 000 RGB resized)"
    rng = np.random.default_rng(0)
    ids = cv2.resize(rng.integers(0, 12, (36, 64)).astype(np.uint8), (W_PX, H_PX), interpolation=cv2.INTER_NEAREST)
    lm = get_label_map("semantic_drone")
    pal = np.array([c.color for c in lm.classes], dtype=np.uint8)
    rgb = pal[cv2.resize(rng.integers(0, 24, (36, 64)).astype(np.uint8), (W_PX, H_PX),
                         interpolation=cv2.INTER_NEAREST)]
    return ids, rgb, "synthetic"


def _time_ms(fn, repeats: int) -> tuple[float, float, float]:
    """(median wall ms, min wall ms, median CPU ms of this thread).

    The CPU time (time.thread_time) leaves out the time the thread waited while other processes ran, so
    it stays meaningful on a shared, overloaded machine; wall time is what a user waits.
    """
    fn()  # warm-up: builds and caches the look-up tables
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return 1000.0 * float(np.median(wall)), 1000.0 * float(np.min(wall)), 1000.0 * float(np.median(cpu))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    ids, rgb, what = _masks()
    print(f"masks: {what}, {W_PX}x{H_PX}; median of {args.repeats} runs, 1 thread")
    rows = [
        ("to_ranks ids (aeroscapes)", lambda: to_ranks(ids, "aeroscapes")),
        ("to_ranks RGB (semantic_drone)", lambda: to_ranks(rgb, "semantic_drone")),
        ("to_ranks ids levels=3", lambda: to_ranks(ids, "aeroscapes", levels=3)),
        ("to_ranks ids + margin 50 px", lambda: to_ranks(ids, "aeroscapes", margin_px=50)),
        ("to_scores RGB", lambda: to_scores(rgb, "semantic_drone")),
        ("to_scores RGB + Gaussian sigma 10 px", lambda: to_scores(rgb, "semantic_drone", margin_sigma_px=10)),
    ]
    icg = DATA / "semantic_drone"
    if icg.is_dir():
        import torch

        from safeland.training.datasets import SafetyDataset, create_reader
        torch.set_num_threads(1)
        samples = create_reader("semantic_drone", icg).samples("train")[:8]
        ds = SafetyDataset(samples, "semantic_drone-train", resize_px=(512, 768))
        ds_aug = SafetyDataset(samples, "semantic_drone-train", resize_px=(512, 768), crop_px=512, augment=True)
        counter = iter(range(10**9))
        rows += [
            ("SafetyDataset item ICG 1500x1000->768x512", lambda: ds[next(counter) % len(ds)]),
            ("  + crop 512, flips/rot90, jitter", lambda: ds_aug[next(counter) % len(ds_aug)]),
        ]
    print(f"load average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"{'operation':44s} {'wall median ms':>15s} {'wall min ms':>12s} {'CPU median ms':>14s}")
    for name, fn in rows:
        med, best, cpu = _time_ms(fn, args.repeats)
        print(f"{name:44s} {med:15.2f} {best:12.2f} {cpu:14.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
