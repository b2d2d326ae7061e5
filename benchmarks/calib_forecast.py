"""Calibration of the seq2seq forecaster's uncertainty on held-out data: one sigma vs speed-conditioned sigma.

Scores the checkpoint's isotropic Gaussian error model on held-out data in metres: the SDD test videos (never
trained on; the default), or with `--eth-ucy-scene S` one ETH/UCY scene's test file (give that scene's
leave-one-out model):
mean negative log-likelihood of the 2-D errors (lower is better) and the share of errors within 2 sigma
(a calibrated Gaussian gives 1 - exp(-2) = 0.865), over all windows and per bin of the last observed speed,
once with the single per-step `sigma_m` and once with `sigma_m_by_speed`. With `--scene-memory` the errors are
those of the forecasts corrected by the default scene memory (replayed per recording), and a third column
scores the memory's own sigma (`SceneMemory.sigma`: `sigma_m_by_speed` blended with the errors made so far in
the recording).

Run: python benchmarks/calib_forecast.py [--model CKPT] [--data ../shared/data] [--eth-ucy-scene S] [--scene-memory]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NOMINAL_2SIGMA = 1.0 - np.exp(-2.0)


def scores(err2: np.ndarray, sigma: np.ndarray) -> tuple[float, float]:
    """(mean NLL, share within 2 sigma) of squared 2-D errors err2 (N, T) under sigma (N, T), same units."""
    from safeland.dynamic.forecast.evaluate import gaussian_nll

    return gaussian_nll(err2, sigma), float((np.sqrt(err2) < 2.0 * sigma).mean())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None, help="seq2seq checkpoint (default: the shipped weights)")
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"), help="shared data folder")
    ap.add_argument("--eth-ucy-scene", default=None, help="score on this ETH/UCY scene's test file instead of SDD")
    ap.add_argument("--scene-memory", action="store_true", help="score the forecasts corrected by the scene memory")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from safeland.dynamic.forecast import load_windows
    from safeland.dynamic.forecast.predictors import SIGMA_SPEED_EDGES_M_S, speed_bins
    from safeland.dynamic.forecast.seq2seq import load_predictor

    p = load_predictor(args.model)
    if p.sigma_m_by_speed is None:
        print("this checkpoint has no speed-conditioned sigma (trained before it existed); retrain or re-ensemble")
        return 2
    traj = Path(args.data) / "trajectories"
    if args.eth_ucy_scene:
        d = load_windows("eth_ucy", traj / "eth_ucy", p.obs_len, p.pred_len, scene=args.eth_ucy_scene,
                         split="test", neighbours=p.neighbours, neighbour_history=p.neighbour_history)
        where = f"ETH/UCY {args.eth_ucy_scene} test"
    else:
        d = load_windows("sdd", traj / "sdd", p.obs_len, p.pred_len, scene="test", neighbours=p.neighbours,
                         neighbour_history=p.neighbour_history)
        where = "SDD test"
    w, s = d["windows"], d["m_per_unit"]
    w_m = w * s[:, None, None]
    mean = p.predict(w[:, :p.obs_len], gsd_m=s, neighbours=d.get("neighbours")).mean
    bins = speed_bins(w_m[:, :p.obs_len], p.sigma_speed_edges_m)
    models = {"one sigma": np.broadcast_to(p.sigma_m, mean.shape[:2]), "by speed": p.sigma_m_by_speed[bins]}
    if args.scene_memory:
        from safeland.dynamic.forecast.evaluate import with_scene_memory

        mean, _, memory_sigma = with_scene_memory(mean, w, p.obs_len, s, {}, d, models["by speed"] / s[:, None])
        models["memory's sigma"] = memory_sigma * s[:, None]
        where += ", with the scene memory"
    err2 = (((mean - w[:, p.obs_len:]) * s[:, None, None]) ** 2).sum(-1)
    edges = (0.0, *SIGMA_SPEED_EDGES_M_S, np.inf)
    print(f"{where}, {len(w)} windows, {p.pred_len} steps; 2-sigma share of a calibrated Gaussian: "
          f"{NOMINAL_2SIGMA:.3f}")
    print(f"{'windows':28s} {'n':>5s}   " + "   ".join(f"{m:>22s}" for m in models))
    print(f"{'':34s}   " + "   ".join(f"{'NLL':>10s} {'2-sigma':>11s}" for _ in models))
    groups = [("all", np.ones(len(w), bool))] + [
        (f"last speed {edges[i]:g}-{edges[i + 1]:g} m/s", bins == i) for i in range(len(edges) - 1)]
    for name, sel in groups:
        if not sel.any():
            continue
        cells = [scores(err2[sel], sig[sel]) for sig in models.values()]
        print(f"{name:28s} {int(sel.sum()):5d}   " + "   ".join(f"{n:10.3f} {c:11.3f}" for n, c in cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
