"""Validation figures of seq2seq checkpoints for model selection (never the test splits), 8 -> 12 at 2.5 fps.

Prints one JSON line: ADE/FDE (metres) and their ratio to constant velocity on the SDD validation videos
(phase 0 = the evaluation protocol, 419 windows) and on the ETH/UCY val files of all scenes (5,521 windows,
de-duplicated like `data.eth_ucy.scene: all` in training). Several checkpoints = the mean of their predictions
(what `safeland forecast-ensemble` would ship). `--by-speed` adds, per data section, the ADE ratio of the
windows grouped by the agent's last observed speed (where the model gains on constant velocity, and where not).

    python benchmarks/val_forecast.py CKPT [CKPT ...] [--data ../shared/data] [--by-speed]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+", help="seq2seq checkpoints (several: predictions averaged)")
    ap.add_argument("--data", default="../shared/data", help="shared data folder")
    ap.add_argument("--by-speed", action="store_true", help="also the ADE ratio per last-observed-speed bin")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from safeland.dynamic.forecast.seq2seq import load_predictor
    from safeland.training.forecast import build_windows, val_scores

    traj = Path(args.data) / "trajectories"
    predictors = [load_predictor(c) for c in args.checkpoints]
    k = max(p.neighbours for p in predictors)
    hist = max(p.neighbour_history for p in predictors)
    # the training code's own validation windows (metres; SDD phase 0), tagged by data section, with the
    # neighbour states a social model reads
    data = build_windows({"obs": 8, "pred": 12, "model": {"neighbours": k, "neighbour_history": hist}, "data": {
        "eth_ucy": {"root": traj / "eth_ucy", "scene": "all"},
        "sdd": {"root": traj / "sdd", "train": "train", "val": "val", "phases": 1}}})
    val, source = data["val"].astype(np.float64), data["val_source"]
    last = val[:, 7:8]
    nbr = None
    if k > 0:  # build_windows gives them relative to the last observed point; predict wants them absolute
        nbr = data["val_nbr"].astype(np.float64)
        nbr[..., :2] += last
    mean = np.mean([p.predict(val[:, :8], neighbours=nbr).mean for p in predictors], axis=0)  # metres
    sc = val_scores(mean - last, val - last, 8, source)
    out = {"checkpoints": args.checkpoints}
    for name, src in (("sdd_val", "sdd"), ("eth_ucy_val", "eth_ucy")):
        a, f, ra, rf = (sc[f"{src}_{k}"] for k in ("ade_m", "fde_m", "ade_ratio", "fde_ratio"))
        out[name] = {"n": int((source == src).sum()), "ade_m": round(a, 4), "fde_m": round(f, 4),
                     "cv_ade_m": round(a / ra, 4), "cv_fde_m": round(f / rf, 4),
                     "ade_ratio": round(ra, 4), "fde_ratio": round(rf, 4)}
        if args.by_speed:
            out[name]["by_speed"] = speed_breakdown(val[source == src], mean[source == src])
    print(json.dumps(out))
    return 0


SPEED_BINS_M_S = (0.0, 0.3, 1.0, 1.6, np.inf)  # standing / slow, walking slowly, walking, fast (bikes, runners)


def speed_breakdown(windows: np.ndarray, pred: np.ndarray, dt_s: float = 0.4) -> dict:
    """ADE of seq2seq and constant velocity per bin of the last observed speed (metres, 8 observed steps)."""
    from safeland.dynamic.forecast import ade_fde
    from safeland.dynamic.forecast.predictors import ConstantVelocity

    obs, fut = windows[:, :8], windows[:, 8:]
    ade_s2s, _ = ade_fde(pred, fut)
    ade_cv, _ = ade_fde(ConstantVelocity(fut.shape[1]).predict(obs).mean, fut)
    speed = np.linalg.norm(obs[:, -1] - obs[:, -2], axis=-1) / dt_s
    out = {}
    for lo, hi in zip(SPEED_BINS_M_S[:-1], SPEED_BINS_M_S[1:]):
        sel = (speed >= lo) & (speed < hi)
        if sel.any():
            out[f"{lo:g}-{hi:g} m/s"] = {"share": round(float(sel.mean()), 3),
                                         "cv_ade_m": round(float(ade_cv[sel].mean()), 4),
                                         "ade_ratio": round(float(ade_s2s[sel].mean() / ade_cv[sel].mean()), 4)}
    return out


if __name__ == "__main__":
    sys.exit(main())
