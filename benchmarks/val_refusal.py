"""Choose the disagreement threshold of the refusal on unfamiliar ground (docs/landing.md) on validation.

    python benchmarks/val_refusal.py [--model default] [--split val] [--scales 1,0.5,0.25] \
        [--thresholds none,1,0.5,0.35,0.25,0.15] [--min-confidences 0.5] [--views flip,0.5|none] \
        [--members M2[,M3...]] [--json OUT]

For every image of the landing benchmark's datasets (Semantic Drone, AeroScapes) and every ground scale, the
model's maps are computed once (the 1x map, the `--views`, the 1x maps of the ensemble `--members`, the 2x
pass of the default cautious map), then `safeland.landing.evaluate_landing` runs on the landing map of each
threshold (`none` = today's cautious map, no check; T = `Predictor.predict_checked(max_disagreement=T)`,
which `safeland evaluate-landing --max-disagreement T [--check-models M2,...]` runs), each landing rule's
`--min-confidences` (the ordinal head's own confidence, `LandingSpec.min_confidence`), and both evaluation
label maps (Table 4.1 and -train). Prints one row per (threshold, min confidence, dataset, scale, label map):
unsafe landings / landings, availability. The pair is then chosen as the one with the highest mean
availability among those with no unsafe landing on every validation row; test is run once with the CLI.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

import numpy as np

DATASETS = ("semantic_drone", "aeroscapes")


def landing_map(one, others, fine, t):
    """The map `Predictor.predict_checked(max_disagreement=t)` lands on, from its parts computed once: the 1x
    map, the views' maps and the finer zooms' maps (t None = `predict_with_cautious`, no check)."""
    from safeland.static.merge import disagreement, merge_cautious, refuse_where

    if t is None:
        return merge_cautious([one] + fine)
    checked = refuse_where(merge_cautious([one] + others), disagreement([one] + others) > t)
    return merge_cautious([checked] + fine)


def main() -> None:
    from safeland.training.datasets import create_reader
    from safeland.static.predictor import Predictor
    from safeland.landing import LandingSpec, evaluate_landing

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    ap.add_argument("--split", default="val")
    ap.add_argument("--scales", default="1,0.5,0.25")
    ap.add_argument("--thresholds", default="none,1,0.5,0.35,0.25,0.15")
    ap.add_argument("--min-confidences", default="0.5")
    ap.add_argument("--views", default="flip,0.5", help="flip and/or working-resolution factors, or none")
    ap.add_argument("--members", default="", metavar="M[,M...]",
                    help="other models of an ensemble whose 1x maps join the views (evaluate-landing --check-models)")
    ap.add_argument("--limit", type=int, default=None, help="first N images of each split")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--datasets", default=",".join(DATASETS),
                    help="which of the landing benchmark's datasets to choose on (e.g. semantic_drone alone for a "
                         "model that must not see AeroScapes, the leave-one-dataset-out test)")
    args = ap.parse_args()
    views = () if args.views == "none" else tuple(v if v == "flip" else float(v) for v in args.views.split(","))
    thresholds = [None if t == "none" else float(t) for t in args.thresholds.split(",")]
    base = Predictor.load(args.model, threads=args.threads)
    member_paths = [m for m in args.members.split(",") if m]
    members = [Predictor.load(m, threads=args.threads) for m in member_paths]
    confidences = [float(c) for c in args.min_confidences.split(",")]
    # the benchmark's default footprint: 1.5 m disc at 0.02 m/px
    specs = {c: LandingSpec(gsd_m=0.02, top_k=1, min_confidence=c) for c in confidences}
    rows, t0 = [], time.time()
    for scale in (float(s) for s in args.scales.split(",")):
        pred = base.for_ground_scale(scale)
        scaled_members = tuple(m.for_ground_scale(scale) for m in members)
        for ds in args.datasets.split(","):
            reader = create_reader(ds, Path(args.data) / ds)
            samples = list(reader.samples(args.split))[: args.limit]
            cache: dict[str, tuple] = {}

            def maps_of(rgb):
                key = hashlib.md5(rgb.tobytes()).hexdigest()
                if key not in cache:  # 1x map, views, 2x pass: everything the thresholds need, once
                    one = pred.predict(rgb)
                    others = (pred.predict_views(rgb, views=views) if views else []) + \
                        pred.predict_members(rgb, members=scaled_members)
                    cache[key] = (one, others, pred.predict_zooms(rgb, zooms=(2.0,)))
                return cache[key]

            for t, c, lm in [(t, c, lm) for t in thresholds for c in confidences for lm in ("", "-train")]:
                r = evaluate_landing(lambda rgb, t=t: landing_map(*maps_of(rgb), t), samples, specs[c],
                                     label_map=f"{ds}{lm}" if lm else reader.default_label_map,
                                     progress=False, ground_scale=scale)
                m = r["model"]
                rows.append({"threshold": t, "min_confidence": c, "dataset": ds, "scale": scale,
                             "label_map": lm or "table4.1",
                             "n": m["n_images"], "unsafe": m["n_unsafe_landings"], "landings": m["n_landings"],
                             "availability": m["availability"], "oracle_availability": r["oracle"]["availability"],
                             "center_unsafe": r["center"]["n_unsafe_landings"]})
                print(f"t={'none' if t is None else t:<5} c={c:<4} {ds:<15} x{scale:<5} {lm or 'table4.1':<9} "
                      f"unsafe {m['n_unsafe_landings']}/{m['n_landings']}  availability "
                      f"{m['availability']:.3f} (oracle {r['oracle']['availability']:.3f})  "
                      f"centre unsafe {r['center']['n_unsafe_landings']}/{r['center']['n_landings']}  "
                      f"[{time.time() - t0:.0f} s]", flush=True)
    pairs = [(t, c) for t in thresholds for c in confidences]
    of = {p: [r for r in rows if (r["threshold"], r["min_confidence"]) == p] for p in pairs}
    avail = {p: float(np.mean([r["availability"] for r in of[p]])) for p in pairs}
    unsafe = {p: sum(r["unsafe"] for r in of[p]) for p in pairs}
    for p in pairs:
        print(f"t={'none' if p[0] is None else p[0]} min_confidence={p[1]}: unsafe landings {unsafe[p]} over "
              f"all rows, mean availability {avail[p]:.3f}")
    safe = [p for p in pairs if unsafe[p] == 0]
    best = max(safe, key=lambda p: (avail[p], -1 if p[0] is None else p[0], -p[1])) if safe else None
    print("(threshold, min confidence) with no unsafe landing on every row:", safe)
    print("chosen (highest mean availability among them):", best)
    if args.json:
        Path(args.json).write_text(json.dumps({"split": args.split, "views": list(views),
                                               "members": member_paths, "rows": rows,
                                               "safe_pairs": safe, "chosen": best}, indent=1))


if __name__ == "__main__":
    main()
