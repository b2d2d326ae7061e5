"""Does the forecaster, and its scene memory, hold up on jittery tracks like a tracker's?

The ETH/UCY tracks are hand-annotated; live, the forecaster and the scene memory see a tracker's box centres,
which jitter. This adds independent Gaussian noise (std `--noise-m` per axis, seeded) to every observed and
future position of the agents' own tracks (the neighbours' states stay as annotated), lets constant velocity,
the leave-one-out seq2seq ensembles and the scene memory (which then learns from the noisy futures) forecast
from the noisy tracks, and scores every forecast against the clean future. Mean over the five scenes of ADE
and FDE in metres, and as ratios to constant velocity on the same noisy tracks (the ratio of the mean ADEs, as
in bench_forecast.py).

    python benchmarks/noisy_tracks_forecast.py [--data ../shared/data] [--runs runs/fc9]
        [--loo-prefix loo_e32mix5_] [--noise-m 0,0.05,0.1] [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

OBS, PRED = 8, 12


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data", help="shared data folder")
    ap.add_argument("--runs", default="runs/fc9", help="folder with <prefix><scene>/model.pt")
    ap.add_argument("--loo-prefix", default="loo_e32mix5_", help="leave-one-out run folders")
    ap.add_argument("--noise-m", default="0,0.05,0.1", help="comma-separated noise std per axis, metres")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from safeland.dynamic.forecast import ade_fde
    from safeland.dynamic.forecast.data import ETH_UCY_SCENES, load_windows
    from safeland.dynamic.forecast.evaluate import with_scene_memory
    from safeland.dynamic.forecast.predictors import ConstantVelocity
    from safeland.dynamic.forecast.seq2seq import load_predictor

    root = Path(args.data) / "trajectories" / "eth_ucy"
    noises = [float(x) for x in args.noise_m.split(",")]
    print("| noise std (m) | CV ADE / FDE (m) | seq2seq alone | seq2seq + memory | CV + memory |")
    print("|---|---|---|---|---|")
    for noise in noises:
        sums = {k: np.zeros(2) for k in ("cv", "alone", "memory", "cv_memory")}
        for scene in ETH_UCY_SCENES:
            p = load_predictor(Path(args.runs) / f"{args.loo_prefix}{scene}" / "model.pt")
            d = load_windows("eth_ucy", root, OBS, PRED, scene=scene, split="test", neighbours=p.neighbours,
                             neighbour_history=p.neighbour_history)
            clean = d["windows"]
            rng = np.random.default_rng(args.seed)
            noisy = clean + rng.normal(0.0, noise, clean.shape)
            future = clean[:, OBS:]
            forecasts = {"cv": ConstantVelocity(PRED).predict(noisy[:, :OBS]).mean,
                         "alone": p.predict(noisy[:, :OBS], neighbours=d["neighbours"]).mean}
            for name, base in (("memory", "alone"), ("cv_memory", "cv")):  # ETH/UCY: metres already
                forecasts[name] = with_scene_memory(forecasts[base], noisy, OBS, d["m_per_unit"], {}, d)[0]
            for k, f in forecasts.items():
                a, fd = ade_fde(f, future)
                sums[k] += [a.mean(), fd.mean()]
        n = len(ETH_UCY_SCENES)
        cells = [f"{sums['cv'][0] / n:.3f} / {sums['cv'][1] / n:.3f}"] + [
            f"{sums[k][0] / n:.3f} / {sums[k][1] / n:.3f} m ({sums[k][0] / sums['cv'][0]:.3f} / "
            f"{sums[k][1] / sums['cv'][1]:.3f} x)" for k in ("alone", "memory", "cv_memory")]
        print(f"| {noise:g} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
