"""Forecasts per agent class on the held-out Stanford Drone videos: constant velocity, the shipped seq2seq
forecaster (one network for every class) and the forecaster by class (`safeland.dynamic.forecast.classes`: each window
forecast by its class's network, as `VideoSafety` dispatches by the detector's class), each with and without the
scene memory; ADE/FDE in metres, 8 -> 12 samples at 2.5 fps.

Each class is read on its own (`load_windows(..., labels=(class,))`), so a window's neighbours are agents of
the same class only. A class with fewer than `--min-windows` windows is reported as too few to measure.
`--phases 12` reads every 2.5 fps sampling phase of each video (12 times the windows of the same tracks; what
the per-class settings were chosen on, for the validation videos' few bikers). `--class-forecaster
two_wheeler=PATH` tries a per-class checkpoint instead of the shipped one.

    python benchmarks/bench_forecast_classes.py [--data ../shared/data] [--split test|val] [--phases 1]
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
    ap.add_argument("--phases", type=int, default=1, help="2.5 fps sampling phases per video (1 = the protocol)")
    ap.add_argument("--class-forecaster", action="append", default=[], metavar="CLASS=PATH",
                    help="a per-class forecaster instead of the shipped one (repeatable; CLASS=default = none)")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from safeland.errors import SafelandError
    from safeland.dynamic.forecast.classes import detector_class, load_class_forecaster, parse_class_forecasters
    from safeland.dynamic.forecast.evaluate import evaluate_predictor, make_predictor

    root = Path(args.data) / "trajectories" / "sdd"
    if not root.is_dir():
        print(f"bench_forecast_classes: {root} not found; pass --data (the shared data folder)")
        return 2
    try:
        by_class = load_class_forecaster(by_class=parse_class_forecasters(args.class_forecaster))
    except SafelandError as exc:
        print(f"bench_forecast_classes: {exc}")
        return 2
    cv, s2s = make_predictor("cv", 12), make_predictor("seq2seq", 12)
    own = {c: Path(f.info.get("path", "?")).name for c, f in by_class.by_class.items()}
    print(f"SDD {args.split}, {args.phases} sampling phase(s), 8 -> 12 at 2.5 fps, ADE / FDE in metres (ratio to "
          f"constant velocity); by class: {own or 'no per-class forecaster'}, others the shipped default")
    print("| class | windows | constant velocity | seq2seq | seq2seq + scene memory | by class | "
          "by class + scene memory |")
    print("|---|---|---|---|---|---|---|")
    for name in CLASSES:
        kw = dict(scene=args.split, labels=(name,), phases=args.phases)
        try:
            r_cv, d = evaluate_predictor(cv, "sdd", root, **kw)
        except SafelandError as exc:
            print(f"| {name} | 0 | ({exc}) | | | | |")
            continue
        n = len(d["windows"])
        if n < args.min_windows:
            print(f"| {name} | {n} | too few to measure | | | | |")
            continue

        def cell(r):
            return (f"{r['ade_m']:.3f} / {r['fde_m']:.3f} ({r['ade_m'] / r_cv['ade_m']:.2f}x / "
                    f"{r['fde_m'] / r_cv['fde_m']:.2f}x)")

        cells = [cell(evaluate_predictor(s2s, "sdd", root, **kw)[0]),
                 cell(evaluate_predictor(s2s, "sdd", root, scene_memory={}, **kw)[0])]
        if detector_class(name) in by_class.by_class:
            cells += [cell(evaluate_predictor(by_class, "sdd", root, **kw)[0]),
                      cell(evaluate_predictor(by_class, "sdd", root, scene_memory={}, **kw)[0])]
        else:
            cells += ["= seq2seq", "= seq2seq + scene memory"]
        print(f"| {name} | {n} | {r_cv['ade_m']:.3f} / {r_cv['fde_m']:.3f} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
