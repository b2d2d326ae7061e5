"""Trajectory forecasting results table: constant velocity vs seq2seq, ADE/FDE, 8 -> 12 at 2.5 fps.

ETH/UCY rows use the leave-one-out models <runs>/<prefix><scene>/model.pt, trained without the test scene:
the shipped recipe is `safeland forecast-train configs/forecast.yaml --set data.eth_ucy.scene=<scene>
--out runs/fc6/loo_hf_<scene>` (the docs' table: `--runs runs/fc6 --loo-prefix loo_hf_`); the older
6-epoch ETH/UCY-only ones are `configs/forecast_loo_<scene>.yaml`. The SDD row uses the shipped default
weights (trained on the SDD train videos only) on the held-out SDD test videos. Also times the predictors.

    python benchmarks/bench_forecast.py [--data ../shared/data] [--runs runs/forecast] [--loo-prefix loo_]
        [--model CKPT] [--scene-memory] [--json OUT]

With --scene-memory the seq2seq forecasts of each recording are corrected by a scene memory with its default
settings (`safeland.dynamic.forecast.memory`, replayed in time order); constant velocity stays as it is.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="../shared/data", help="shared data folder")
    ap.add_argument("--runs", default="runs/forecast", help="folder with loo_<scene>/model.pt")
    ap.add_argument("--loo-prefix", default="loo_", help="leave-one-out run folders are <runs>/<prefix><scene>")
    ap.add_argument("--model", default=None, help="seq2seq checkpoint for SDD (default: shipped weights)")
    ap.add_argument("--scene-memory", action="store_true", help="seq2seq with the scene memory (default settings)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from safeland.dynamic.forecast.data import ETH_UCY_SCENES, SDD_SPLITS
    from safeland.dynamic.forecast.evaluate import evaluate_predictor, evaluate_windows, make_predictor
    from safeland.dynamic.forecast.seq2seq import load_predictor

    traj = Path(args.data) / "trajectories"
    rows = []
    cv = make_predictor("cv", 12)
    memory = {} if args.scene_memory else None

    def both(s2s, dataset: str, root: Path, scene: str):
        """CV and seq2seq on the same windows, read once (with the neighbours a social model needs)."""
        if s2s is None:
            return evaluate_predictor(cv, dataset, root, scene=scene)[0], None, None
        r_s, d = evaluate_predictor(s2s, dataset, root, scene=scene, scene_memory=memory)
        return evaluate_windows(cv, d["windows"], 8, d["m_per_unit"]), r_s, d

    for scene in ETH_UCY_SCENES:
        ck = Path(args.runs) / f"{args.loo_prefix}{scene}" / "model.pt"
        r_cv, r_s, _ = both(load_predictor(ck) if ck.is_file() else None, "eth_ucy", traj / "eth_ucy", scene)
        rows.append({"set": f"eth_ucy/{scene}", "n": r_cv["n"], "unit": "m", "cv": r_cv, "seq2seq": r_s,
                     "seq2seq_model": str(ck)})
    s2s = load_predictor(args.model)
    r_cv, r_s2s, d = both(s2s, "sdd", traj / "sdd", "test")
    rows.append({"set": "sdd/test (" + ", ".join(SDD_SPLITS["test"]) + ")", "n": len(d["windows"]), "unit": "px",
                 "cv": r_cv, "seq2seq": r_s2s, "seq2seq_model": s2s.info["path"]})

    def fmt(r, k):
        return "n/a" if r is None else f"{r[k]:.3f}" if r[k] < 10 else f"{r[k]:.2f}"

    print("| set | n | CV ADE | CV FDE | seq2seq ADE | seq2seq FDE | ADE ratio | FDE ratio |")
    print("|---|---|---|---|---|---|---|---|")
    eth = [r for r in rows if r["set"].startswith("eth_ucy") and r["seq2seq"] is not None]
    for r in rows:
        s = r["seq2seq"]
        ra = "" if s is None else f"{s['ade'] / r['cv']['ade']:.3f}"
        rf = "" if s is None else f"{s['fde'] / r['cv']['fde']:.3f}"
        print(f"| {r['set']} ({r['unit']}) | {r['n']} | {fmt(r['cv'], 'ade')} | {fmt(r['cv'], 'fde')} | "
              f"{fmt(s, 'ade')} | {fmt(s, 'fde')} | {ra} | {rf} |")
        if r["unit"] == "px":
            print(f"| {r['set']} (m, per-video scale) | {r['n']} | {r['cv']['ade_m']:.3f} | {r['cv']['fde_m']:.3f} | "
                  f"{s['ade_m']:.3f} | {s['fde_m']:.3f} | {s['ade_m'] / r['cv']['ade_m']:.3f} | "
                  f"{s['fde_m'] / r['cv']['fde_m']:.3f} |")
    if len(eth) == len(ETH_UCY_SCENES):
        sa = np.mean([r["seq2seq"]["ade"] for r in eth])
        sf = np.mean([r["seq2seq"]["fde"] for r in eth])
        ca, cf = np.mean([r["cv"]["ade"] for r in eth]), np.mean([r["cv"]["fde"] for r in eth])
        print(f"| eth_ucy mean of 5 scenes (m) | | {ca:.3f} | {cf:.3f} | {sa:.3f} | {sf:.3f} | {sa / ca:.3f} | "
              f"{sf / cf:.3f} |")

    # latency: one batch of 32 tracks (a busy frame) and one track, seq2seq on CPU, 1 thread
    obs = d["windows"][:32, :8]
    nbr = d.get("neighbours")
    for n in (1, 32):
        kw = {"gsd_m": d["m_per_unit"][:n], "neighbours": None if nbr is None else nbr[:n]}
        s2s.predict(obs[:n], **kw)
        t0 = time.perf_counter()
        reps = 20
        for _ in range(reps):
            s2s.predict(obs[:n], **kw)
        print(f"seq2seq predict, {n} track(s): {1000 * (time.perf_counter() - t0) / reps:.1f} ms (CPU, 1 thread)")
    if args.scene_memory:  # a full memory (its default capacity) correcting one busy frame of 32 tracks
        from safeland.dynamic.forecast.memory import SceneMemory

        mem = SceneMemory()
        rng = np.random.default_rng(0)
        full = rng.normal(0, 10, (mem.max_items, 8, 2))
        mem.update(full, full[:, -1:] + rng.normal(0, 1, (mem.max_items, 12, 2)), full[:, -1:].repeat(12, 1))
        fc = s2s.predict(obs, gsd_m=d["m_per_unit"][:32], neighbours=None if nbr is None else nbr[:32]).mean
        t0 = time.perf_counter()
        for _ in range(reps):
            mem.correct(obs, fc)
        print(f"scene memory correct, 32 tracks, {len(mem)} remembered: "
              f"{1000 * (time.perf_counter() - t0) / reps:.1f} ms (CPU)")
    if args.json:
        from safeland.io import write_json

        write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
