"""Forecasts per agent class on the held-out Stanford Drone videos: the shipped seq2seq forecaster (with and
without its scene memory) against constant velocity, ADE/FDE in metres, 8 -> 12 samples at 2.5 fps.

Each class is read on its own (`load_windows(..., labels=(class,))`), so a window's neighbours are agents of
the same class only. A class with fewer than `--min-windows` windows is reported as too few to measure.

    python benchmarks/bench_forecast_classes.py [--data ../shared/data] [--split test]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLASSES = ("Pedestrian", "Biker", "Skater", "Cart", "Car", "Bus")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--split", default="test", help="SDD split (test, val) or scene/videoN")
    ap.add_argument("--min-windows", type=int, default=50)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from safeland.errors import SafelandError
    from safeland.forecast.evaluate import evaluate_predictor, make_predictor

    root = Path(args.data) / "trajectories" / "sdd"
    if not root.is_dir():
        print(f"bench_forecast_classes: {root} not found; pass --data (the shared data folder)")
        return 2
    cv, s2s = make_predictor("cv", 12), make_predictor("seq2seq", 12)
    print(f"SDD {args.split}, 8 -> 12 at 2.5 fps, ADE / FDE in metres (ratio to constant velocity)")
    print("| class | windows | constant velocity | seq2seq | seq2seq + scene memory |")
    print("|---|---|---|---|---|")
    for name in CLASSES:
        try:
            r_cv, d = evaluate_predictor(cv, "sdd", root, scene=args.split, labels=(name,))
        except SafelandError as exc:
            print(f"| {name} | 0 | ({exc}) | | |")
            continue
        n = len(d["windows"])
        if n < args.min_windows:
            print(f"| {name} | {n} | too few to measure | | |")
            continue
        r_s, _ = evaluate_predictor(s2s, "sdd", root, scene=args.split, labels=(name,))
        r_m, _ = evaluate_predictor(s2s, "sdd", root, scene=args.split, labels=(name,), scene_memory={})

        def cell(r):
            return (f"{r['ade_m']:.3f} / {r['fde_m']:.3f} ({r['ade_m'] / r_cv['ade_m']:.2f}x / "
                    f"{r['fde_m'] / r_cv['fde_m']:.2f}x)")

        print(f"| {name} | {n} | {r_cv['ade_m']:.3f} / {r_cv['fde_m']:.3f} | {cell(r_s)} | {cell(r_m)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
