"""Scene memory for ETH/UCY leave-one-out forecasts: does the scene's own past traffic correct the model?

A drone hovering over a scene sees people walk through it for minutes. `safeland.dynamic.forecast.memory.replay`
corrects each forecast with the errors the forecaster made on earlier agents of the same recording that were
near and moving alike, using only futures that had happened by the window's last observed frame. The memory's
settings (radius_m, velocity_m_s, shrink) are scored on the leave-one-out validation files (mean over the five
scenes of ADE / constant-velocity ADE) and the best is only then scored on the test recordings, beside the
default memory, which picks among its candidate settings online (see also scene_memory_nested.py: validation
files are seen scenes, and unseen ones want other settings).

    python benchmarks/scene_memory_forecast.py [--data ../shared/data] [--runs runs/fc8] [--loo-prefix loo_mix4e_]
        [--radius 1,2,3] [--velocity 0.15,0.3,0.6] [--shrink 8,16,32] [--standing-m-s 0]

The models run without the standing-agent rule by default (`--standing-m-s 0`, as when the memory settings were
chosen); `--standing-m-s 0.1` gives the shipped predictor's behaviour.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

OBS, PRED = 8, 12


def recordings(predictor, root: Path, scene: str, split: str) -> list[dict]:
    """Each file of a leave-one-out split: its windows, last observed frames and the model's forecasts."""
    from safeland.dynamic.forecast.data import load_windows

    d = load_windows("eth_ucy", root, OBS, PRED, scene=scene, split=split, neighbours=predictor.neighbours,
                     neighbour_history=predictor.neighbour_history)
    pred = predictor.predict(d["windows"][:, :OBS], neighbours=d["neighbours"]).mean  # ETH/UCY: metres
    out = []
    for r, step in enumerate(d["frame_steps"]):
        m = d["recording"] == r
        out.append({"windows": d["windows"][m], "last_frame": d["last_frame"][m], "frame_step": step,
                    "pred": pred[m]})
    return out


def memory_forecasts(recs: list[dict], setting: dict | None) -> list[np.ndarray]:
    """Each recording's forecasts replayed with a fresh scene memory of these settings ({} = the defaults,
    None = no memory: the model's own forecasts)."""
    from safeland.dynamic.forecast.memory import SceneMemory, replay

    return [r["pred"] if setting is None else
            replay(r["windows"], r["pred"], r["last_frame"], r["frame_step"], SceneMemory(**setting)) for r in recs]


def ratios(recs: list[dict], preds: list[np.ndarray]) -> tuple[float, float]:
    """ADE and FDE of the given forecasts / those of constant velocity, over all windows of the recordings."""
    from safeland.dynamic.forecast import ade_fde
    from safeland.dynamic.forecast.predictors import ConstantVelocity

    w = np.concatenate([r["windows"] for r in recs])
    ade, fde = ade_fde(np.concatenate(preds), w[:, OBS:])
    ade_cv, fde_cv = ade_fde(ConstantVelocity(PRED).predict(w[:, :OBS]).mean, w[:, OBS:])
    return float(ade.mean() / ade_cv.mean()), float(fde.mean() / fde_cv.mean())


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data", help="shared data folder")
    ap.add_argument("--runs", default="runs/fc8", help="folder with <prefix><scene>/model.pt")
    ap.add_argument("--loo-prefix", default="loo_mix4e_", help="leave-one-out model folders <runs>/<prefix><scene>")
    ap.add_argument("--radius", type=floats, default=[1.0, 2.0, 3.0], help="radius_m values to try")
    ap.add_argument("--velocity", type=floats, default=[0.15, 0.3, 0.6], help="velocity_m_s values to try")
    ap.add_argument("--shrink", type=floats, default=[8.0, 16.0, 32.0], help="shrink values to try")
    ap.add_argument("--standing-m-s", type=float, default=0.0, help="standing-agent rule of the predictor (m/s)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from safeland.dynamic.forecast.data import ETH_UCY_SCENES
    from safeland.dynamic.forecast.seq2seq import load_predictor

    root = Path(args.data) / "trajectories" / "eth_ucy"
    data = {}
    for s in ETH_UCY_SCENES:
        p = load_predictor(Path(args.runs) / f"{args.loo_prefix}{s}" / "model.pt", standing_m_s=args.standing_m_s)
        data[s] = {split: recordings(p, root, s, split) for split in ("val", "test")}

    def mean_ratios(split: str, setting: dict | None) -> dict:
        """Mean over the scenes of the ADE and FDE ratios to constant velocity, and each scene's ADE ratio."""
        per = {}
        for s in ETH_UCY_SCENES:
            recs = data[s][split]
            per[s] = ratios(recs, memory_forecasts(recs, setting))
        return {"ade_ratio": round(float(np.mean([v[0] for v in per.values()])), 4),
                "fde_ratio": round(float(np.mean([v[1] for v in per.values()])), 4),
                "ade_ratio_per_scene": {s: round(v[0], 4) for s, v in per.items()}}

    rows = []
    for r, v, k in itertools.product(args.radius, args.velocity, args.shrink):
        setting = {"radius_m": r, "velocity_m_s": v, "shrink": k}
        rows.append({"setting": setting, "val": mean_ratios("val", setting)})
        print(json.dumps(rows[-1]), flush=True)
    best = min(rows, key=lambda row: row["val"]["ade_ratio"])
    print(json.dumps({"model alone": {"val": mean_ratios("val", None), "test": mean_ratios("test", None)},
                      "chosen on val": {**best, "test": mean_ratios("test", best["setting"])},
                      "default (online choice)": {"val": mean_ratios("val", {}), "test": mean_ratios("test", {})}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
