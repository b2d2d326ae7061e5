"""ADE/FDE evaluation of a forecaster on a dataset selection (`safeland evaluate --dataset eth_ucy|sdd|mot`,
alias `safeland forecast-eval`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError
from safeland.dynamic.forecast.data import load_windows
from safeland.dynamic.forecast.predictors import ConstantVelocity, ade_fde


def make_predictor(model: str, pred_len: int):
    """'cv' -> ConstantVelocity; 'seq2seq' or 'default' -> the shipped weights; anything else -> a checkpoint
    path (a forecaster written by `safeland train` with task: forecast)."""
    if model == "cv":
        return ConstantVelocity(pred_len)
    from safeland.dynamic.forecast.seq2seq import load_predictor

    if model in ("seq2seq", "default"):
        return load_predictor(None)
    if not Path(model).is_file():
        raise SafelandError(f"model {model}: not cv, seq2seq, default or an existing checkpoint file")
    return load_predictor(model)


def evaluate_windows(predictor, wins: np.ndarray, obs: int, gsd_m: np.ndarray | None = None,
                     neighbours: np.ndarray | None = None, scene_memory: dict | None = None,
                     timeline: dict | None = None, classes=None) -> dict:
    """ADE/FDE of `predictor` on windows float (N, obs + pred, 2) in data units.

    Args:
        gsd_m: float (N,) metres per unit of each window (NaN = unknown). Needed by the seq2seq model
            (it works in metres); ade_m/fde_m are reported when every window has a scale.
        neighbours: float (N, K, W) other agents at each window's last observed step (`load_windows`), for a
            social seq2seq model.
        scene_memory: `SceneMemory` settings ({} = its defaults): correct the forecasts of each recording
            with the errors made on its earlier agents, replayed in time order (`safeland.dynamic.forecast.memory`).
        timeline: with scene_memory, when each window was observed: the "recording", "last_frame" and
            "frame_steps" entries of `load_windows`.
        classes: (N,) each window's class name (`load_windows`' "labels"), for a forecaster by class
            (`safeland.dynamic.forecast.classes.ClassForecaster`); other forecasters ignore it.

    Returns:
        {"n", "ade", "fde"} in data units, plus "ade_m", "fde_m" where scales are known; where the predictor
        gives a sigma, its calibration: "nll" (mean Gaussian negative log-likelihood of the 2-D errors per
        step, data units; "nll_m" in metres) and "within_2sigma" (share of errors within 2 sigma; 0.865 for a
        calibrated Gaussian); with scene_memory, "scene_memory_choice": per recording, the settings the memory
        was using at its end in each speed group (None = no correction) and how many forecasts it had scored,
        and the calibration is that of the memory's sigma.
    """
    n = len(wins)
    if n == 0:
        raise SafelandError("no complete windows of the requested length in this selection; use a shorter "
                            "`obs` / `pred` or another `scene`")
    pred_len = wins.shape[1] - obs
    scales = np.full(n, np.nan) if gsd_m is None else np.asarray(gsd_m, dtype=np.float64)
    known = bool(np.isfinite(scales).all())
    if getattr(predictor, "name", "") == "seq2seq":
        if not known:
            raise SafelandError("the seq2seq model works in metres and this data has no metres-per-pixel "
                                "scale: pass gsd_m (or use `model` cv)")
        by_class = {"classes": classes} if hasattr(predictor, "by_class") else {}
        fc = predictor.predict(wins[:, :obs], gsd_m=scales, pred_len=pred_len, neighbours=neighbours, **by_class)
    else:
        fc = predictor.predict(wins[:, :obs])
    mean, choice = fc.mean[:, :pred_len], None
    sigma = None if fc.sigma is None else np.broadcast_to(fc.sigma, fc.mean.shape[:2])[:, :pred_len]
    if scene_memory is not None:
        mean, choice, sigma = with_scene_memory(mean, wins, obs, scales, scene_memory, timeline, sigma)
    a, f = ade_fde(mean, wins[:, obs:])
    res = {"n": int(n), "ade": float(a.mean()), "fde": float(f.mean())}
    if known:
        res["ade_m"] = float((a * scales).mean())
        res["fde_m"] = float((f * scales).mean())
    if sigma is not None:
        err2 = ((mean - wins[:, obs:]) ** 2).sum(-1)
        res["nll"] = gaussian_nll(err2, sigma)
        if known:
            res["nll_m"] = gaussian_nll(err2 * scales[:, None] ** 2, sigma * scales[:, None])
        res["within_2sigma"] = float((np.sqrt(err2) < 2.0 * sigma).mean())
    if choice is not None:
        res["scene_memory_choice"] = choice
    return res


def gaussian_nll(err2: np.ndarray, sigma: np.ndarray) -> float:
    """Mean negative log-likelihood of 2-D errors (squared norms err2, (N, P)) under an isotropic Gaussian of
    per-axis std sigma (N, P), same units."""
    return float((np.log(2.0 * np.pi * sigma ** 2) + err2 / (2.0 * sigma ** 2)).mean())


def with_scene_memory(pred: np.ndarray, wins: np.ndarray, obs: int, scales: np.ndarray, settings: dict,
                      timeline: dict | None, sigma: np.ndarray | None = None):
    """Forecasts (N, P, 2, data units) corrected by a fresh scene memory per recording (working in metres),
    per recording the memory's final choice: {"recording", "leaders" (per speed group), "scored"}, and the
    memory's sigma (N, P, data units) for the forecaster's `sigma` (None if not given)."""
    from safeland.dynamic.forecast.memory import SceneMemory, replay

    if timeline is None:
        raise SafelandError("scene memory needs to know when each window was observed (load_windows' "
                            "recording, last_frame and frame_steps)")
    if not np.isfinite(scales).all():
        raise SafelandError("the scene memory works in metres and this data has no metres-per-pixel scale: "
                            "pass gsd_m")
    out, choice = pred.copy(), []
    out_sigma = None if sigma is None else np.array(sigma, np.float64)
    s = scales[:, None, None]
    sources = timeline.get("sources")
    for r in np.unique(timeline["recording"]):
        m = timeline["recording"] == r
        memory = SceneMemory(**settings)
        corrected = replay(wins[m] * s[m], pred[m] * s[m], timeline["last_frame"][m],
                           timeline["frame_steps"][int(r)], memory, obs=obs,
                           sigma=None if sigma is None else out_sigma[m] * s[m, 0])
        if sigma is not None:
            corrected, memory_sigma = corrected
            out_sigma[m] = memory_sigma / s[m, 0]
        out[m] = corrected / s[m]
        choice.append({"recording": str(sources[int(r)]) if sources else int(r), "leaders": memory.leaders(),
                       "scored": memory.scored})
    return out, choice, out_sigma


def evaluate_predictor(predictor, dataset: str, root: str | os.PathLike, obs: int = 8, pred: int = 12,
                       scene_memory: dict | None = None, scene: str | None = None, split: str = "test",
                       frame_step: int | None = None, gsd_m: float | None = None,
                       labels: tuple[str, ...] | None = None, phases: int = 1) -> tuple[dict, dict]:
    """Windows of a selection (scene, split, frame_step, gsd_m = metres per pixel of MOT data, labels: as
    `load_windows`; phases: SDD sampling phases, as `load_windows`), with the neighbour states a social model needs, and the predictor's ADE/FDE on them (with
    `scene_memory` settings: corrected by a scene memory, see `evaluate_windows`).

    Returns:
        (figures of `evaluate_windows`, the `load_windows` dict)
    """
    k = int(getattr(predictor, "neighbours", 0))
    d = load_windows(dataset, root, obs, pred, neighbours=k,
                     neighbour_history=int(getattr(predictor, "neighbour_history", 1)), scene=scene, split=split,
                     frame_step=frame_step, gsd_m=gsd_m, labels=labels, phases=phases)
    return evaluate_windows(predictor, d["windows"], obs, d["m_per_unit"], d.get("neighbours"),
                            scene_memory=scene_memory, timeline=d, classes=d.get("labels")), d


def evaluate(dataset: str, root: str | os.PathLike, model: str = "cv", obs: int = 8, pred: int = 12,
             scene: str | None = None, split: str = "test", frame_step: int | None = None,
             gsd_m: float | None = None, labels: tuple[str, ...] | None = None,
             scene_memory: dict | None = None) -> dict:
    """Load windows, run the predictor, return a JSON-ready dict (see `evaluate_windows`)."""
    from safeland.dynamic.forecast.memory import SceneMemory

    predictor = make_predictor(model, pred)
    figures, d = evaluate_predictor(predictor, dataset, root, obs, pred, scene=scene, split=split,
                                    frame_step=frame_step, gsd_m=gsd_m, labels=labels,
                                    scene_memory=scene_memory)
    res = {"dataset": dataset, "root": str(root), "scene": scene, "split": split if dataset == "eth_ucy" else None,
           "model": model, "obs": obs, "pred": pred, "frame_step": frame_step, "unit": d["unit"],
           "neighbours": int(getattr(predictor, "neighbours", 0)),
           "scene_memory": None if scene_memory is None else SceneMemory(**scene_memory).settings()}
    res.update(figures)
    res["sources"] = d["sources"]
    return res
