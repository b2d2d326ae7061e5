"""Scene memory settings on unseen scenes: leave-two-out models stand in for the unseen test scene.

The scene memory exists to correct what a forecaster gets wrong in a scene it never saw. The leave-one-out
validation files cannot show that: they are other parts of the training scenes, where the model has no
scene-level bias left to correct, so they under-state how far the memory should be trusted. Here, for each
test scene s and each other scene v, a model trained without s *and* v (10 models, one per pair) is run on
v's test recordings ("pseudo-targets"), and fixed memory settings are scored there, next to the default
memory (which picks among its candidate settings online). Each scene s also gets the fixed setting with the
lowest mean ADE / CV over its own four pseudo-targets (s's recordings never scored for s's choice). With
--runs, the leave-one-out ensembles are then scored on the real test recordings: alone, with the earlier
fixed default (2 m, 0.3 m/s, shrink 32), with each scene's pseudo-target choice, with the setting best over
all 20 pseudo-targets (not a clean held-out choice: it scored every scene's recordings) and with the default.

    python benchmarks/scene_memory_nested.py [--data ../shared/data] [--nested runs/nested] [--train] [--jobs 2]
        [--radius 2,3] [--velocity 0.15,0.2,0.3] [--shrink 1,2,4,32]
        [--runs runs/fc9 --loo-prefix loo_e32mix4_]

--train first trains the missing leave-two-out models (`safeland forecast-train configs/forecast_loo_social.yaml
--set data.eth_ucy.scene=A --set data.eth_ucy.exclude_scene=B`, 16 epochs, about 3 min each on one core).
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scene_memory_forecast import OBS, PRED, floats, memory_forecasts, ratios, recordings  # noqa: E402


def train_missing(pairs, nested: Path, eth_ucy: Path, jobs: int) -> None:
    def train(pair):
        a, b = pair
        out = nested / f"m_{a}_{b}"
        cmd = ["safeland", "forecast-train", "configs/forecast_loo_social.yaml", "--set", f"data.eth_ucy.root={eth_ucy}",
               "--set", f"data.eth_ucy.scene={a}", "--set", f"data.eth_ucy.exclude_scene={b}", "--out", str(out)]
        with open(nested / f"m_{a}_{b}.log", "w") as log:
            subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=True)
        print(f"trained {out}", flush=True)

    todo = [p for p in pairs if not (nested / f"m_{p[0]}_{p[1]}" / "model.pt").is_file()]
    nested.mkdir(parents=True, exist_ok=True)
    with ThreadPoolExecutor(max(1, jobs)) as pool:
        list(pool.map(train, todo))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data", help="shared data folder")
    ap.add_argument("--nested", default="runs/nested", help="folder of the leave-two-out models m_<a>_<b>/")
    ap.add_argument("--train", action="store_true", help="train the missing leave-two-out models first")
    ap.add_argument("--jobs", type=int, default=2, help="trainings run side by side with --train")
    ap.add_argument("--radius", type=floats, default=[2.0, 3.0], help="radius_m values to try")
    ap.add_argument("--velocity", type=floats, default=[0.15, 0.2, 0.3], help="velocity_m_s values to try")
    ap.add_argument("--shrink", type=floats, default=[1.0, 2.0, 4.0, 32.0], help="shrink values to try")
    ap.add_argument("--runs", default=None, help="then score the leave-one-out ensembles <runs>/<prefix><scene>")
    ap.add_argument("--loo-prefix", default="loo_e32mix4_", help="leave-one-out model folders <runs>/<prefix><scene>")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from safeland.dynamic.forecast import ade_fde
    from safeland.dynamic.forecast.data import ETH_UCY_SCENES
    from safeland.dynamic.forecast.predictors import ConstantVelocity
    from safeland.dynamic.forecast.seq2seq import load_predictor

    eth_ucy, nested = (Path(args.data) / "trajectories" / "eth_ucy").resolve(), Path(args.nested)
    pairs = list(itertools.combinations(ETH_UCY_SCENES, 2))
    if args.train:
        train_missing(pairs, nested, eth_ucy, args.jobs)
    missing = [f"{nested}/m_{a}_{b}/model.pt" for a, b in pairs if not (nested / f"m_{a}_{b}" / "model.pt").is_file()]
    if missing:
        raise SystemExit(f"missing leave-two-out models ({', '.join(missing)}); run with --train to make them")

    pseudo = {}  # (target s, pseudo-target v) -> recordings of v forecast by the model trained without s and v
    for a, b in pairs:
        p = load_predictor(nested / f"m_{a}_{b}" / "model.pt")
        pseudo[(b, a)], pseudo[(a, b)] = recordings(p, eth_ucy, a, "test"), recordings(p, eth_ucy, b, "test")

    settings = [None, {}] + [{"radius_m": r, "velocity_m_s": v, "shrink": k}  # {} = the default (online choice)
                             for r, v, k in itertools.product(args.radius, args.velocity, args.shrink)]
    scores = []
    for setting in settings:
        per_pair = {key: ratios(recs, memory_forecasts(recs, setting))[0] for key, recs in pseudo.items()}
        per_target = {s: float(np.mean([per_pair[(s, v)] for v in ETH_UCY_SCENES if v != s])) for s in ETH_UCY_SCENES}
        scores.append(per_target)
        print(json.dumps({"setting": setting, "pseudo_target_ade_ratio": {s: round(x, 4) for s, x in per_target.items()},
                          "mean": round(float(np.mean(list(per_target.values()))), 4)}), flush=True)
    chosen = {s: settings[2 + int(np.argmin([sc[s] for sc in scores[2:]]))] for s in ETH_UCY_SCENES}
    overall = settings[2 + int(np.argmin([np.mean(list(sc.values())) for sc in scores[2:]]))]
    print(json.dumps({"chosen per scene": chosen, "best over all pseudo-targets": overall}), flush=True)
    if args.runs is None:
        return 0

    fixed = {"radius_m": 2.0, "velocity_m_s": 0.3, "shrink": 32.0}
    rows = {"model alone": {}, "fixed 2 m, 0.3 m/s, 32": {}, "per-scene choice": {}, "best over all": {},
            "default (online choice)": {}}
    cv = {}
    for s in ETH_UCY_SCENES:
        recs = recordings(load_predictor(Path(args.runs) / f"{args.loo_prefix}{s}" / "model.pt"), eth_ucy, s, "test")
        w = np.concatenate([r["windows"] for r in recs])
        cv[s] = [x.mean() for x in ade_fde(ConstantVelocity(PRED).predict(w[:, :OBS]).mean, w[:, OBS:])]
        for name, setting in (("model alone", None), ("fixed 2 m, 0.3 m/s, 32", fixed),
                              ("per-scene choice", chosen[s]), ("best over all", overall),
                              ("default (online choice)", {})):
            rows[name][s] = [x.mean() for x in ade_fde(np.concatenate(memory_forecasts(recs, setting)), w[:, OBS:])]
    for name, per in rows.items():  # the docs' summary: mean ADE over the scenes / mean CV ADE (bench_forecast.py)
        ade = sum(v[0] for v in per.values()) / sum(c[0] for c in cv.values())
        fde = sum(v[1] for v in per.values()) / sum(c[1] for c in cv.values())
        print(json.dumps({"test": name, "eth_ucy_mean_ade_ratio": round(ade, 3), "fde_ratio": round(fde, 3),
                          "per_scene_ade_fde_ratio": {s: [round(v[0] / cv[s][0], 3), round(v[1] / cv[s][1], 3)]
                                                      for s, v in per.items()}}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
