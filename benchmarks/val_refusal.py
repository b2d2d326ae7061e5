"""Choose the disagreement threshold of the refusal on unfamiliar ground (docs/landing.md) on validation.

    python benchmarks/val_refusal.py [--model default] [--split val] [--scales 1,0.5,0.25] \
        [--thresholds none,1,0.5,0.35,0.25,0.15] [--views flip,0.5] [--json OUT]

For every image of the landing benchmark's datasets (Semantic Drone, AeroScapes) and every ground scale, the
model's maps are computed once (the 1x map, the `--views`, the 2x pass of the default cautious map), then
`safeland.landing.evaluate_landing` runs on the landing map of each threshold (`none` = today's cautious map,
no check; T = `Predictor.predict_checked(max_disagreement=T)`, which `safeland evaluate-landing
--max-disagreement T` runs) and on both evaluation label maps (Table 4.1 and -train). Prints one row per
(threshold, dataset, scale, label map): unsafe landings / landings, availability, refusals. The threshold is
then chosen as the largest one with no unsafe landing on every validation row; test is run once with the CLI.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path

import numpy as np

DATASETS = ("semantic_drone", "aeroscapes")


def main() -> None:
    from safeland.datasets import create_reader
    from safeland.inference import Predictor, disagreement, merge_cautious, refuse_where
    from safeland.landing import LandingSpec, evaluate_landing

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    ap.add_argument("--split", default="val")
    ap.add_argument("--scales", default="1,0.5,0.25")
    ap.add_argument("--thresholds", default="none,1,0.5,0.35,0.25,0.15")
    ap.add_argument("--views", default="flip,0.5")
    ap.add_argument("--limit", type=int, default=None, help="first N images of each split")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    views = tuple(v if v == "flip" else float(v) for v in args.views.split(","))
    thresholds = [None if t == "none" else float(t) for t in args.thresholds.split(",")]
    base = Predictor.load(args.model, threads=args.threads)
    spec = LandingSpec(gsd_m=0.02, top_k=1)  # the benchmark's default footprint: 1.5 m disc at 0.02 m/px
    rows, t0 = [], time.time()
    for scale in (float(s) for s in args.scales.split(",")):
        pred = base.for_ground_scale(scale)
        for ds in DATASETS:
            reader = create_reader(ds, Path(args.data) / ds)
            samples = list(reader.samples(args.split))[: args.limit]
            cache: dict[str, tuple] = {}

            def maps_of(rgb):
                key = hashlib.md5(rgb.tobytes()).hexdigest()
                if key not in cache:  # 1x map, views, 2x pass: everything the thresholds need, once
                    one = pred.predict(rgb)
                    cache[key] = (one, pred.predict_views(rgb, views=views), pred.predict_zooms(rgb, zooms=(2.0,)))
                return cache[key]

            def landing_map(rgb, t):
                one, others, fine = maps_of(rgb)
                if t is None:
                    return merge_cautious([one] + fine)
                checked = refuse_where(merge_cautious([one] + others), disagreement([one] + others) > t)
                return merge_cautious([checked] + fine)

            for t in thresholds:
                for lm in ("", "-train"):
                    r = evaluate_landing(lambda rgb, t=t: landing_map(rgb, t), samples, spec,
                                         label_map=f"{ds}{lm}" if lm else reader.default_label_map,
                                         progress=False, ground_scale=scale)
                    m = r["model"]
                    rows.append({"threshold": t, "dataset": ds, "scale": scale, "label_map": lm or "table4.1",
                                 "n": m["n_images"], "unsafe": m["n_unsafe_landings"], "landings": m["n_landings"],
                                 "availability": m["availability"], "oracle_availability": r["oracle"]["availability"],
                                 "center_unsafe": r["center"]["n_unsafe_landings"]})
                    print(f"t={'none' if t is None else t:<5} {ds:<15} x{scale:<5} {lm or 'table4.1':<9} "
                          f"unsafe {m['n_unsafe_landings']}/{m['n_landings']}  availability "
                          f"{m['availability']:.3f} (oracle {r['oracle']['availability']:.3f})  "
                          f"centre unsafe {r['center']['n_unsafe_landings']}/{r['center']['n_landings']}  "
                          f"[{time.time() - t0:.0f} s]", flush=True)
    safe = [t for t in thresholds if all(r["unsafe"] == 0 for r in rows if r["threshold"] == t)]
    avail = {t: float(np.mean([r["availability"] for r in rows if r["threshold"] == t])) for t in thresholds}
    best = max(safe, key=lambda t: (avail[t], -1 if t is None else t), default=None) if safe else None
    print("thresholds with no unsafe landing on every row:", ["none" if t is None else t for t in safe])
    print("chosen (highest mean availability among them):", "none" if best is None else best)
    if args.json:
        Path(args.json).write_text(json.dumps({"split": args.split, "views": list(views), "rows": rows,
                                               "safe_thresholds": safe, "chosen": best}, indent=1))


if __name__ == "__main__":
    main()
