"""Would the landing site have stayed clear? Dynamic maps on the real Stanford Drone trajectories.

Replays held-out SDD videos at 2.5 fps. Every `--every` samples a landing is requested inside a square
window (`--window-m`) centred on a randomly chosen agent's current position (so the request falls where
people are), and a site is chosen on the scene's map with `select_sites` (nominal mode, `--footprint-m` plus
`--margin-m`) on the window's part of the scene map, as a drone hovering over the request point would see it.
The shared data have no imagery here, so the static map is "safe" everywhere; what differs between the methods is only how the moving agents are drawn:

- none: agents ignored (the static map alone);
- current: a disc (`--radius-m`, plus the falloff band) at each agent's current position, no forecast;
- cv: corridors from constant velocity with per-step sigma calibrated on the SDD training videos;
- seq2seq: corridors from the shipped forecaster with its online scene memory (`safeland.dynamic.corridors.DynamicSafety`'s
  default).

A landing is *intruded* when any agent (from the recorded ground truth, seen by the tracker yet or not) comes
within the footprint radius + the body radius of the site centre at the decision sample or during the next
`--horizon` samples (12 = 4.8 s, the forecasters' horizon). The table prints, per method, the share of
requests given a site, the share of those intruded, and the median clearance to the nearest agent over the
horizon. It also prints the thesis' Ch. 5 map metrics, MSE and WMSE (safety overestimated weighs 3x), of each
method's map in the request window against the map drawn from where the agents seen at the request really go
during the horizon (sigma 0).

    python benchmarks/dynamic_landing.py [--root ../shared/data/trajectories/sdd] [--split test]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland import metrics  # noqa: E402
from safeland.dynamic.corridors import DynamicSafety, dynamic_score  # noqa: E402
from safeland.dynamic.forecast import data as fdata  # noqa: E402
from safeland.dynamic.forecast.live import LiveForecaster  # noqa: E402
from safeland.dynamic.forecast.predictors import ConstantVelocity  # noqa: E402
from safeland.landing import LandingSpec, select_sites  # noqa: E402
from safeland.types import SafetyMap  # noqa: E402

METHODS = ("none", "current", "cv", "seq2seq")


def calibrated_cv(root: Path, obs: int, pred: int) -> ConstantVelocity:
    """Constant velocity with per-step sigma (metres) from the SDD training videos."""
    d = fdata.load_windows("sdd", root, obs, pred, scene="train")
    w = d["windows"] * d["m_per_unit"][:, None, None]
    cv = ConstantVelocity(pred)
    cv.calibrate(w[:, :obs], w[:, obs:])
    return cv


def positions_by_sample(ts: fdata.TrackSet, gsd_m: float) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for f in np.unique(ts.frame):
        sel = ts.frame == f
        out[int(f)] = (ts.track[sel], ts.xy[sel] * gsd_m)
    return out


def make_forecaster(method: str, cell_m: float, frame_step: int, cv_m: ConstantVelocity):
    if method in ("none", "current"):
        return "current"
    if method == "cv":  # sigma in map cells, the units the forecaster is fed
        cv = ConstantVelocity(cv_m.pred_len, sigma=cv_m.sigma / cell_m)
        return LiveForecaster(predictor=cv, memory=None, gsd_m=cell_m, frame_step=frame_step)
    return LiveForecaster(gsd_m=cell_m, frame_step=frame_step)


def true_dynamic_score(shape, ids, positions_cells, next_frames, samples, args) -> np.ndarray:
    """The dynamic score map drawn from where the agents seen now really go next (sigma 0): the reference the
    Ch. 5 MSE / WMSE compare the maps with. An agent that leaves the recording keeps its last position."""
    paths = np.repeat(positions_cells[:, None], max(len(next_frames), 1), axis=1)
    for j, g in enumerate(next_frames):
        g_ids, g_xy = samples[g]
        where = {int(i): p for i, p in zip(g_ids, g_xy / args.cell_m)}
        for a, i in enumerate(ids):
            paths[a, j] = where.get(int(i), paths[a, j - 1] if j else positions_cells[a])
    score, _ = dynamic_score(shape, positions_cells, paths, None, args.radius_m / args.cell_m)
    return np.minimum(score, 0.75)  # under the uniform static score, as the methods' maps are


def run_video(video: str, root: Path, args, cv_m: ConstantVelocity, rng: np.random.Generator) -> dict:
    scales = fdata.read_sdd_scales(root / "estimated_scales.yaml")
    gsd_m = scales[video]
    ts = fdata.read_sdd(root / video / "annotations.txt", gsd_m=gsd_m)
    samples = positions_by_sample(ts, gsd_m)
    frames = sorted(samples)
    extent = ts.xy.max(0) * gsd_m + args.window_m / 2
    w_cells, h_cells = (int(np.ceil(v / args.cell_m)) for v in extent)
    dyn = {m: DynamicSafety(gsd_m=args.cell_m, frame_step=ts.frame_step, radius_m=args.radius_m,
                            forecaster=make_forecaster(m, args.cell_m, ts.frame_step, cv_m)) for m in METHODS}
    reach = args.footprint_m / 2 + args.radius_m
    results = {m: {"requests": 0, "sites": 0, "intruded": 0, "clearance": [], "mse": [], "wmse": []} for m in METHODS}
    for k, f in enumerate(frames):
        ids, xy_m = samples[f]
        decide = k >= 8 and (k - 8) % args.every == 0 and len(ids) > 0
        if decide:
            centre = xy_m[rng.integers(len(ids))]
            lo = np.floor((centre - args.window_m / 2) / args.cell_m).astype(int).clip(0)
            hi = np.ceil((centre + args.window_m / 2) / args.cell_m).astype(int)
            ranks = np.full((h_cells, w_cells), 3, np.uint8)
            static = SafetyMap(score=np.full(ranks.shape, 0.75, np.float32), ranks=ranks,
                               confidence=np.ones(ranks.shape, np.float32))
            future = [samples[g][1] for g in frames[k:k + args.horizon + 1]]
            truth = true_dynamic_score(static.shape, ids, xy_m / args.cell_m, frames[k + 1:k + args.horizon + 1],
                                       samples, args)
        for m in METHODS:
            # every method's forecaster sees every sample (its history); only decisions draw a map
            if not decide:
                if m != "none":
                    dyn[m].observe(f, ids, xy_m / args.cell_m)
                continue
            update_map = static if m == "none" else dyn[m].update(f, static, ids, xy_m / args.cell_m).map
            r = results[m]
            r["requests"] += 1
            window = (slice(lo[1], hi[1]), slice(lo[0], hi[0]))
            r["mse"].append(metrics.score_mse(update_map.score[window], truth[window]))
            r["wmse"].append(metrics.wmse(update_map.score[window], truth[window]))
            # the drone looks straight down at the requested window: its map is the window's part of the scene
            crop = SafetyMap(score=update_map.score[lo[1]:hi[1], lo[0]:hi[0]],
                             ranks=update_map.ranks[lo[1]:hi[1], lo[0]:hi[0]],
                             confidence=update_map.confidence[lo[1]:hi[1], lo[0]:hi[0]])
            sel = select_sites(crop, LandingSpec(gsd_m=args.cell_m, footprint_m=args.footprint_m,
                                                 margin_m=args.margin_m, mode="nominal", top_k=1))
            if sel.best is None:
                continue
            r["sites"] += 1
            site_m = (np.asarray(sel.best.center_px, np.float64) + lo) * args.cell_m
            nearest = min(float(np.linalg.norm(p - site_m, axis=1).min()) if len(p) else np.inf for p in future)
            r["clearance"].append(nearest)
            r["intruded"] += int(nearest < reach)
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=str(ROOT.parent / "shared/data/trajectories/sdd"))
    ap.add_argument("--split", default="test", help="SDD split, scene or scene/videoN (default: test)")
    ap.add_argument("--window-m", type=float, default=12.0)
    ap.add_argument("--cell-m", type=float, default=0.25)
    ap.add_argument("--footprint-m", type=float, default=1.5)
    ap.add_argument("--margin-m", type=float, default=0.5)
    ap.add_argument("--radius-m", type=float, default=0.5)
    ap.add_argument("--horizon", type=int, default=12)
    ap.add_argument("--every", type=int, default=5, help="samples between landing requests (5 = 2 s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    root = Path(args.root)
    t0 = time.time()
    cv_m = calibrated_cv(root, 8, 12)
    total = {m: {"requests": 0, "sites": 0, "intruded": 0, "clearance": [], "mse": [], "wmse": []} for m in METHODS}
    for i, video in enumerate(fdata.sdd_video_dirs(root, args.split)):
        res = run_video(video, root, args, cv_m, np.random.default_rng([args.seed, i]))
        for m in METHODS:
            for key in ("requests", "sites", "intruded"):
                total[m][key] += res[m][key]
            for key in ("clearance", "mse", "wmse"):
                total[m][key] += res[m][key]
        print(f"{video}: " + ", ".join(f"{m} {res[m]['intruded']}/{res[m]['sites']}" for m in METHODS), flush=True)
    print(f"\nSDD {args.split}: window {args.window_m:g} m, footprint {args.footprint_m:g} m + margin "
          f"{args.margin_m:g} m, agent radius {args.radius_m:g} m, horizon {args.horizon} samples "
          f"({args.horizon / 2.5:.1f} s)  [{time.time() - t0:.0f} s]")
    # WMSE = 3 x (overestimated part) + (the rest), so the overestimated part of the MSE is (WMSE - MSE) / 2
    print("| agents drawn as | requests | site given | intruded (of sites) | median clearance m | map MSE | map WMSE "
          "| MSE where safety is overestimated |")
    print("|---|---|---|---|---|---|---|---|")
    for m in METHODS:
        r = total[m]
        given = r["sites"] / max(r["requests"], 1)
        intr = r["intruded"] / max(r["sites"], 1)
        med = float(np.median(r["clearance"])) if r["clearance"] else float("nan")
        print(f"| {m} | {r['requests']} | {given:.1%} | {intr:.1%} ({r['intruded']}) | {med:.2f} | "
              f"{np.mean(r['mse']):.4f} | {np.mean(r['wmse']):.4f} | {(np.mean(r['wmse']) - np.mean(r['mse'])) / 2:.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
