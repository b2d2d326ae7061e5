"""Validation figures for the standing-agent rule: tracks slower than T m/s get the constant-velocity forecast.

For each threshold T: the mean over the five ETH/UCY scenes of the leave-one-out validation ADE / CV (each
scene's leave-one-out model, with and without the scene memory's default settings) and the SDD validation
ADE / CV of the shipped model (metres). Validation only: the choice of `STANDING_M_S` is made here.

    python benchmarks/val_standing.py [--data ../shared/data] [--runs runs/fc8] [--loo-prefix loo_mix4e_]
        [--thresholds 0,0.1,0.2,0.3]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scene_memory_forecast import OBS, floats, memory_forecasts, ratios, recordings  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data", help="shared data folder")
    ap.add_argument("--runs", default="runs/fc8", help="folder with <prefix><scene>/model.pt")
    ap.add_argument("--loo-prefix", default="loo_mix4e_", help="leave-one-out model folders <runs>/<prefix><scene>")
    ap.add_argument("--thresholds", type=floats, default=[0.0, 0.1, 0.2, 0.3], help="standing thresholds (m/s)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from safeland.dynamic.forecast.data import ETH_UCY_SCENES, load_windows
    from safeland.dynamic.forecast.seq2seq import load_predictor

    traj = Path(args.data) / "trajectories"
    sdd = load_windows("sdd", traj / "sdd", OBS, 12, scene="val", neighbours=8)
    for t in args.thresholds:
        eth, eth_mem = [], []
        for s in ETH_UCY_SCENES:
            p = load_predictor(Path(args.runs) / f"{args.loo_prefix}{s}" / "model.pt", standing_m_s=t)
            recs = recordings(p, traj / "eth_ucy", s, "val")
            eth.append(ratios(recs, [r["pred"] for r in recs])[0])
            eth_mem.append(ratios(recs, memory_forecasts(recs, {}))[0])
        shipped = load_predictor(standing_m_s=t)
        s = sdd["m_per_unit"][:, None, None]
        pred = shipped.predict(sdd["windows"][:, :OBS], gsd_m=sdd["m_per_unit"], neighbours=sdd["neighbours"]).mean
        sdd_ratio = ratios([{"windows": sdd["windows"] * s}], [pred * s])[0]
        print(json.dumps({"standing_m_s": t, "eth_ucy_loo_val_ade_ratio": round(float(np.mean(eth)), 4),
                          "with_scene_memory": round(float(np.mean(eth_mem)), 4),
                          "sdd_val_ade_ratio": round(sdd_ratio, 4)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
