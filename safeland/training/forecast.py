"""Training the seq2seq forecaster: `safeland train CONFIG` with `task: forecast` (`forecast-train` is an alias).

The config is read by the one loader, `safeland.training.config.load_config` (`base:` configs, `--set` overrides), which
fills `FORECAST_DEFAULTS` and calls `check_config` here. Checkpoints are ordinary safeland checkpoints
(`safeland.models.checkpoint`, output_kind "trajectory"): the window, units and calibrated sigma are in their
`extra`, the resume state of last.pt in `extra.train_state`.

Config keys (see configs/forecast.yaml):
    task: forecast.
    out_dir: run folder (checkpoints last.pt / best.pt, summary.json, model.pt = best weights + sigma).
    obs, pred: window lengths in steps (8/12 benchmark protocol, 15/8 thesis).
    model: {hidden, embed, layers, dropout, heading_frame, neighbours, neighbour_radius_m, social_rollout,
        neighbour_history} (heading_frame: predict in each track's own direction-of-travel frame; neighbours: how
        many other agents present at the last observed step the model sees, 0 = the thesis' single-track model;
        neighbour_radius_m: only those within this distance, None = all; social_rollout: re-see them from the
        predicted state at every step; neighbour_history: displacements per neighbour, 1 = its current
        velocity; see Seq2SeqAttention).
    train: {epochs, batch_size, lr, teacher_forcing, rotate, mirror, seed, threads, max_minutes, grad_clip,
        weight_decay, loss, init_from, select, speed_scale, obs_noise_m}. mirror: reflect a random half of the
        windows each epoch (left and right turns are equally likely a priori). speed_scale: [lo, hi] = scale
        every window (and its neighbours) by a fresh uniform factor each epoch, i.e. the same paths walked faster
        or slower (scenes differ in walking speed); None = off. obs_noise_m: standard deviation (metres) of
        Gaussian jitter added to the observed positions only, each window and epoch (0 = off). select: how the
        kept epoch is chosen on validation:
        "ade" = lowest ADE over all validation windows pooled (ETH/UCY's 5,521 windows outweigh SDD's 419),
        "ratio" = lowest mean over the data sections (eth_ucy, sdd) of ADE / constant-velocity ADE, so each
        dataset counts the same. init_from: a single forecaster's checkpoint (a run's model.pt) whose
        weights start the run (fine-tuning); its model section must match; an ensemble (e.g. "shipped", the
        shipped weights) needs init_member, the index of the member to start from (refused without it).
    data.eth_ucy: {root, scene, exclude_scene}: scene "all" = every scene's train/val portion (files
        de-duplicated by name), or one scene name = that scene's leave-one-out train/val splits (test scene
        unseen); exclude_scene (optional, with one scene) = also leave out a second scene's recordings.
    data.sdd: {root, train, val, phases, val_phases, labels}: train/val = SDD split names or video lists;
        phases = how many 2.5 fps sampling phases of each training video to use (1..12); val_phases = the same
        for the validation videos (default 1: phase 0 alone; more for a class with few validation tracks);
        labels = the SDD classes to keep (default all).
Relative paths are resolved against the current folder. All windows are converted to metres.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError
from safeland.machine import cap_threads
from safeland.dynamic.forecast import data as fdata
from safeland.training.settings import (BOOL, NAME, STRING, STRINGS, Kind, check_schema, config_error,
                                        number_range_pair, one_of, optional)
from safeland.models.seq2seq import neighbour_width
from safeland.dynamic.forecast.predictors import (SIGMA_SPEED_EDGES_M_S, ConstantVelocity, ade_fde, residual_sigma,
                                          residual_sigma_by_speed)

FORECAST_DEFAULTS = {
    "task": "forecast",
    "obs": 8, "pred": 12,
    "model": {"hidden": 64, "embed": 32, "layers": 2, "dropout": 0.3, "heading_frame": False,
              "neighbours": 0, "neighbour_radius_m": None, "social_rollout": False, "neighbour_history": 1},
    "train": {"epochs": 20, "batch_size": 128, "lr": 2e-3, "teacher_forcing": 0.1, "rotate": True, "mirror": False,
              "speed_scale": None, "obs_noise_m": 0.0,
              "seed": 0, "threads": 1, "max_minutes": 30.0, "grad_clip": 1.0, "weight_decay": 0.0, "loss": "mse",
              "init_from": None, "init_member": None, "select": "ade"},
}


def check_config(cfg: dict, source: str = "config") -> dict:
    """Check a forecast config already merged over `FORECAST_DEFAULTS` (by `safeland.training.config.load_config`)
    against `FORECAST_TYPES` and `SETTING_RANGES`; drops data sections set to null. Returns the config."""
    if "out" in cfg:
        raise SafelandError(f"{source}: 'out' is now 'out_dir' (as in every training config); rename it")
    if isinstance(cfg.get("data"), dict):  # `sdd: null` (or --set data.sdd=null) drops a base config's section
        cfg["data"] = {k: v for k, v in cfg["data"].items() if v is not None}
    check_schema(cfg, FORECAST_TYPES, SETTING_RANGES, source=source)
    if not cfg.get("out_dir"):
        raise SafelandError(f"{source}: missing 'out_dir' (the run folder); add one or pass `out_dir`")
    if not cfg.get("data"):
        raise SafelandError(f"{source}: missing 'data' (eth_ucy and/or sdd sections)")
    for name, section in cfg["data"].items():
        if "root" not in section:
            raise config_error(source, f"data.{name} needs a 'root' (the folder of its trajectory files)")
    return cfg


SPLIT_OR_VIDEOS = Kind("a split name or a list of video names (or null)", lambda v: v is None or isinstance(v, str)
                       or (isinstance(v, list) and all(isinstance(x, str) for x in v)))
# Every setting that is not a number of SETTING_RANGES (safeland.training.settings.Kind); with SETTING_RANGES
# this names every key of a forecast config: any other is refused.
FORECAST_TYPES = {
    "task": one_of("forecast"), "out_dir": NAME,
    "model.heading_frame": BOOL, "model.social_rollout": BOOL,
    "train.rotate": BOOL, "train.mirror": BOOL, "train.speed_scale": number_range_pair(0),
    "train.loss": one_of("mse", "l2"), "train.select": one_of("ade", "ratio"), "train.init_from": optional(STRING),
    "data.eth_ucy.root": NAME, "data.eth_ucy.scene": NAME, "data.eth_ucy.exclude_scene": optional(STRING),
    "data.sdd.root": NAME, "data.sdd.train": SPLIT_OR_VIDEOS, "data.sdd.val": SPLIT_OR_VIDEOS,
    "data.sdd.labels": optional(STRINGS),
}
# Every numeric setting: (lowest, highest, integer?, None allowed?), as in safeland.training.config.SETTING_RANGES.
SETTING_RANGES = {
    "obs": (2, None, True, False), "pred": (1, None, True, False),
    "model.hidden": (1, None, True, False), "model.embed": (1, None, True, False),
    "model.layers": (1, None, True, False), "model.dropout": (0, 0.99, False, False),
    "model.neighbours": (0, None, True, False), "model.neighbour_radius_m": ((0,), None, False, True),
    "model.neighbour_history": (1, None, True, False),
    "train.epochs": (1, None, True, False), "train.batch_size": (1, None, True, False),
    "train.lr": (0, None, False, False), "train.teacher_forcing": (0, 1, False, False),
    "train.seed": (0, 2 ** 32 - 1, True, False), "train.threads": (1, None, True, False),
    "train.max_minutes": ((0,), None, False, False), "train.grad_clip": ((0,), None, False, False),
    "train.weight_decay": (0, None, False, False), "train.obs_noise_m": (0, None, False, False),
    "train.init_member": (0, None, True, True),
    "data.sdd.phases": (1, fdata.SDD_SUBSAMPLE, True, False),
    "data.sdd.val_phases": (1, fdata.SDD_SUBSAMPLE, True, False),
}


def _eth_ucy_split_files(root: Path, scene: str, split: str, exclude_scene: str | None = None) -> list[Path]:
    if scene != "all":
        return fdata.eth_ucy_files(root, scene, split, exclude_scene=exclude_scene)
    if exclude_scene is not None:
        raise SafelandError("data.eth_ucy.exclude_scene needs data.eth_ucy.scene to name one scene, not 'all'")
    by_name: dict[str, Path] = {}
    for s in fdata.ETH_UCY_SCENES:
        for f in fdata.eth_ucy_files(root, s, split):
            by_name.setdefault(f.name, f)
    return [by_name[k] for k in sorted(by_name)]


def build_windows(cfg: dict) -> dict:
    """Training and validation windows in metres: {"train": (N, T, 2), "val": (M, T, 2), "counts": {...}}.

    With model.neighbours > 0 also "train_nbr" (N, K, W) and "val_nbr" (M, K, W), W = 2 + 2 x
    model.neighbour_history: the other agents at each window's last observed step, relative to that point, in
    metres (NaN = absent).
    """
    obs, pred = int(cfg["obs"]), int(cfg["pred"])
    k = int(cfg.get("model", {}).get("neighbours", 0))
    hist = int(cfg.get("model", {}).get("neighbour_history", 1))
    tr, va, counts, va_src = [], [], {}, []
    nbrs = {"train": [], "val": []}

    def cut(ts, split: str, scale: float = 1.0) -> np.ndarray:
        if k <= 0:
            return fdata.windows(ts, obs, pred) * scale
        from safeland.dynamic.forecast.seq2seq import neighbour_input  # the conversion prediction uses, too

        w, nb = fdata.windows(ts, obs, pred, neighbours=k, neighbour_history=hist)
        nbrs[split].append(neighbour_input(nb, w[:, obs - 1], np.full(len(w), scale), k,
                                           width=neighbour_width(hist)))
        return w * scale

    if "eth_ucy" in cfg["data"]:
        d = cfg["data"]["eth_ucy"]
        root, scene, exclude = Path(d["root"]), str(d.get("scene", "all")), d.get("exclude_scene")
        for split, dest in (("train", tr), ("val", va)):
            w = [cut(fdata.read_eth_ucy(f), split) for f in _eth_ucy_split_files(root, scene, split, exclude)]
            dest.extend(w)
            counts[f"eth_ucy_{split}"] = int(sum(len(x) for x in w))
            if split == "val":
                va_src.append(np.full(counts["eth_ucy_val"], "eth_ucy"))
    if "sdd" in cfg["data"]:
        d = cfg["data"]["sdd"]
        root = Path(d["root"])
        scales = fdata.read_sdd_scales(root / "estimated_scales.yaml")
        labels = tuple(d["labels"]) if d.get("labels") else None
        phases = int(d.get("phases", 1))
        if not 1 <= phases <= fdata.SDD_SUBSAMPLE:
            raise SafelandError(f"data.sdd.phases must be 1..{fdata.SDD_SUBSAMPLE}, got {phases}")
        val_phases = int(d.get("val_phases", 1))
        if not 1 <= val_phases <= fdata.SDD_SUBSAMPLE:
            raise SafelandError(f"data.sdd.val_phases must be 1..{fdata.SDD_SUBSAMPLE}, got {val_phases}")
        for split, dest, nph in (("train", tr, phases), ("val", va, val_phases)):
            n = 0
            for v in fdata.sdd_video_dirs(root, d.get(split, split)):
                if v not in scales:
                    raise SafelandError(f"{root / 'estimated_scales.yaml'}: no scale for {v}; the model trains "
                                        "in metres")
                for ph in range(nph):
                    ts = fdata.read_sdd(root / v / "annotations.txt", gsd_m=scales[v], labels=labels, phase=ph)
                    w = cut(ts, split, scales[v])
                    dest.append(w)
                    n += len(w)
            counts[f"sdd_{split}"] = n
        va_src.append(np.full(counts["sdd_val"], "sdd"))
    train = np.concatenate(tr).astype(np.float32) if tr else np.zeros((0, obs + pred, 2), np.float32)
    val = np.concatenate(va).astype(np.float32) if va else np.zeros((0, obs + pred, 2), np.float32)
    if len(train) == 0 or len(val) == 0:
        raise SafelandError(f"the config's data gives {len(train)} training and {len(val)} validation windows "
                            f"of {obs}+{pred} steps; check the data roots and splits")
    out = {"train": train, "val": val, "counts": counts, "val_source": np.concatenate(va_src)}
    if k > 0:
        for split in ("train", "val"):
            out[f"{split}_nbr"] = np.concatenate(nbrs[split]).astype(np.float32)
    return out


def make_loss(name: str):
    """'mse' (the thesis: mean squared error of positions, m^2) or 'l2' (mean Euclidean distance, m = ADE).

    MSE is dominated by the few windows with large errors; the L2 (displacement) loss weights every window
    by its error, which is what ADE/FDE measure.
    """
    import torch

    if name == "mse":
        return lambda p, t: torch.mean((p - t) ** 2)
    if name == "l2":
        return lambda p, t: torch.mean(torch.sqrt(((p - t) ** 2).sum(-1) + 1e-9))
    raise SafelandError(f"train.loss must be 'mse' or 'l2', got {name!r}")


def init_weights(model, spec: str, model_cfg: dict, member: int | None = None) -> None:
    """Start from a checkpoint's weights (`train.init_from`: a path or "shipped"); from an ensemble, the weights
    of its member number `member` (`train.init_member`)."""
    from safeland.models.seq2seq import ENSEMBLE_NAME, MODEL_NAME
    from safeland.dynamic.forecast.seq2seq import DEFAULT_WEIGHTS, forecast_extra, model_config
    from safeland.models.checkpoint import load_weights, read_checkpoint

    path = DEFAULT_WEIGHTS if str(spec) == "shipped" else Path(spec)
    ck = read_checkpoint(path)
    forecast_extra(ck)
    if ck["spec"]["name"] == ENSEMBLE_NAME:
        n = int(ck["spec"]["kwargs"]["n_members"])
        if member is None or not 0 <= int(member) < n:
            raise SafelandError(f"train.init_from {path}: is an ensemble of {n} networks; set train.init_member "
                                f"to the member to start from (0..{n - 1}), or fine-tune from one member's model.pt")
        prefix = f"members.{int(member)}."
        ck = {**ck, "spec": {"name": MODEL_NAME,
                             "kwargs": ck["spec"]["kwargs"]["member"]},
              "state_dict": {k[len(prefix):]: v for k, v in ck["state_dict"].items() if k.startswith(prefix)}}
    elif member is not None:
        raise SafelandError(f"train.init_member {member}: {path} holds one network, not an ensemble; drop it")
    have = model_config(ck)
    want = {k: model_cfg.get(k) for k in have}
    if {k: v for k, v in have.items() if k != "dropout"} != {k: v for k, v in want.items() if k != "dropout"}:
        raise SafelandError(f"train.init_from {path}: its model {have} does not match the config's model "
                            f"{want}; copy the checkpoint's model section into the config")
    load_weights(model, ck, f"train.init_from {path}: its weights do not fit the config's model")


def val_scores(p: np.ndarray, val_rel: np.ndarray, obs: int, source: np.ndarray) -> dict:
    """Validation figures of predictions p (N, pred, 2): pooled ADE/FDE (m), per data section ADE/FDE and their
    ratios to constant velocity, and "ratio" = the mean over sections of the ADE ratio (train.select)."""
    cv = ConstantVelocity(p.shape[1]).predict(val_rel[:, :obs]).mean
    a, f = ade_fde(p, val_rel[:, obs:])
    ca, cf = ade_fde(cv, val_rel[:, obs:])
    out = {"val_ade_m": float(a.mean()), "val_fde_m": float(f.mean())}
    ratios = []
    for src in sorted(set(source.tolist())):
        m = source == src
        out[f"{src}_ade_m"], out[f"{src}_fde_m"] = float(a[m].mean()), float(f[m].mean())
        out[f"{src}_ade_ratio"] = float(a[m].mean() / ca[m].mean())
        out[f"{src}_fde_ratio"] = float(f[m].mean() / cf[m].mean())
        ratios.append(out[f"{src}_ade_ratio"])
    out["ratio"] = float(np.mean(ratios))
    return out


def augment(batch, nbr, tcfg: dict, rng: np.random.Generator, obs: int = 8):
    """Training augmentation of windows (B, T, 2) relative to the last observed point and their neighbour
    states (B, K, 2m) or None, applied alike to both: train.rotate, train.mirror, train.speed_scale,
    train.obs_noise_m (the first `obs` steps are the observed ones)."""
    import torch

    from safeland.models.seq2seq import rotate, rotate_states

    if tcfg["rotate"]:
        # a fresh random heading per window and epoch (the thesis used 100 fixed rotations per track;
        # sampling them is the same distribution, cheaper)
        angle = torch.from_numpy(rng.uniform(0, 2 * np.pi, len(batch)).astype(np.float32))
        batch = rotate(batch, angle)
        nbr = None if nbr is None else rotate_states(nbr, angle)
    if tcfg["mirror"]:
        flip = torch.from_numpy(np.where(rng.random(len(batch)) < 0.5, -1.0, 1.0).astype(np.float32))
        batch = torch.stack([batch[..., 0], batch[..., 1] * flip[:, None]], dim=-1)
        if nbr is not None:
            nbr = nbr * torch.stack([torch.ones_like(flip), flip] * (nbr.shape[-1] // 2), dim=-1)[:, None, :]
    if tcfg.get("speed_scale"):
        lo, hi = (float(v) for v in tcfg["speed_scale"])
        if not 0 < lo <= hi:
            raise SafelandError(f"train.speed_scale must be [lo, hi] with 0 < lo <= hi, got {tcfg['speed_scale']}")
        f = torch.from_numpy(rng.uniform(lo, hi, len(batch)).astype(np.float32))
        batch = batch * f[:, None, None]
        nbr = None if nbr is None else nbr * f[:, None, None]
    sd = float(tcfg.get("obs_noise_m") or 0.0)
    if sd < 0:
        raise SafelandError(f"train.obs_noise_m must be >= 0 metres, got {sd}")
    if sd > 0:
        # jitter of the observed positions only (trackers and annotators are noisy, futures are what
        # happened); then re-centre on the jittered last point, as the model sees real tracks
        noise = torch.from_numpy(rng.normal(0.0, sd, (len(batch), obs, 2)).astype(np.float32))
        batch = batch.clone()
        batch[:, :obs] += noise
        shift = batch[:, obs - 1:obs].clone()
        batch = batch - shift
        if nbr is not None:
            nbr = nbr.clone()
            nbr[..., :2] -= shift
    return batch, nbr


def calibration(p: np.ndarray, val_rel: np.ndarray, obs: int, source: np.ndarray, fps: float = 2.5) -> dict:
    """The checkpoint's uncertainty from validation residuals of predictions p (N, pred, 2), metres.

    Each data section (ETH/UCY, SDD) weighs the same, as in `train.select: ratio`, so the few SDD windows are
    not drowned by ETH/UCY's. Returns the checkpoint keys: "sigma_m" (pred,), "sigma_m_by_speed" (bins, pred)
    per bin of the last observed speed (`SIGMA_SPEED_EDGES_M_S`), "sigma_speed_edges_m" (metres per step) and
    "sigma_source".
    """
    sections = sorted(set(source.tolist()))
    w = np.zeros(len(source))
    for src in sections:
        w[source == src] = 1.0 / (source == src).sum()
    edges = np.asarray(SIGMA_SPEED_EDGES_M_S) / fps
    future = val_rel[:, obs:]
    return {"sigma_m": residual_sigma(p, future, w).tolist(),
            "sigma_m_by_speed": residual_sigma_by_speed(p, future, val_rel[:, :obs], edges, w).tolist(),
            "sigma_speed_edges_m": edges.tolist(),
            "sigma_source": f"validation residuals, {len(source)} windows, sections weighted equally "
                            f"({', '.join(sections)}), by last observed speed {list(SIGMA_SPEED_EDGES_M_S)} m/s"}


def _evaluate_m(model, val_rel, obs: int, pred: int, batch: int = 4096,
                val_nbr: np.ndarray | None = None) -> tuple[float, float, np.ndarray]:
    import torch

    model.eval()
    outs = []
    with torch.no_grad():
        for i in range(0, len(val_rel), batch):
            x = torch.from_numpy(val_rel[i:i + batch, :obs])
            nb = None if val_nbr is None else torch.from_numpy(val_nbr[i:i + batch])
            outs.append(model(x, pred, nbr_rel=nb).numpy())
    p = np.concatenate(outs)
    a, f = ade_fde(p, val_rel[:, obs:])
    return float(a.mean()), float(f.mean()), p


class _FiniteGuard:
    """Stops a forecaster's training at a NaN or infinite loss, weights or validation error, before a checkpoint
    of them is written, so last.pt keeps the last finite weights (those of `saved_epoch`, -1 = none yet)."""

    def __init__(self, model, last_path: Path, saved_epoch: int):
        self.model, self.last_path, self.saved_epoch = model, last_path, saved_epoch

    def error(self, what: str, epoch: int) -> SafelandError:
        kept = f"{self.last_path} keeps the weights of epoch {self.saved_epoch + 1}" if self.saved_epoch >= 0 \
            else "no checkpoint was written"
        return SafelandError(f"training stopped in epoch {epoch + 1}: {what} became non-finite; {kept}; lower "
                             "train.lr and start again")

    def check_weights(self, epoch: int) -> None:
        import torch

        if not all(bool(torch.isfinite(t).all()) for t in self.model.state_dict().values() if t.is_floating_point()):
            raise self.error("the weights (NaN or infinite)", epoch)


def train(cfg: dict, resume: bool = False, progress: bool = True, log=print, overwrite: bool = False) -> dict:
    """Train, checkpointing every epoch; returns a summary dict (also written to <out_dir>/summary.json).

    With `resume`, continues from <out_dir>/last.pt (model, optimiser, scheduler, RNG and history). A folder that
    already holds a run is refused unless `resume` or `overwrite` (start afresh, replacing its checkpoints).
    """
    import torch
    from tqdm import tqdm

    from safeland.models.seq2seq import build_model
    from safeland.io import check_out_dir, ensure_out_dir, refuse_earlier_run, write_json

    tcfg = cfg["train"]
    obs, pred = int(cfg["obs"]), int(cfg["pred"])
    refuse_earlier_run(Path(cfg["out_dir"]), ("last.pt", "best.pt", "model.pt"), resume=resume, overwrite=overwrite)
    out = check_out_dir(cfg["out_dir"])  # created below, once data and model are known to be good
    torch.set_num_threads(cap_threads(int(tcfg["threads"]), "train.threads"))
    seed = int(tcfg["seed"])
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    data = build_windows(cfg)
    # positions relative to the last observed point: translation invariance for free
    train_rel = data["train"] - data["train"][:, obs - 1:obs]
    val_rel = data["val"] - data["val"][:, obs - 1:obs]
    train_nbr, val_nbr = data.get("train_nbr"), data.get("val_nbr")
    cv = ConstantVelocity(pred)
    cv_ade, cv_fde = (float(x.mean()) for x in ade_fde(cv.predict(val_rel[:, :obs]).mean, val_rel[:, obs:]))
    log(f"windows: {data['counts']}; validation CV ADE/FDE {cv_ade:.3f}/{cv_fde:.3f} m")

    model = build_model(cfg["model"])
    if tcfg.get("init_from") and not resume:  # on resume, last.pt already holds the fine-tuned weights
        init_weights(model, tcfg["init_from"], cfg["model"], tcfg.get("init_member"))
    opt = torch.optim.Adam(model.parameters(), lr=float(tcfg["lr"]), weight_decay=float(tcfg["weight_decay"]))
    epochs = int(tcfg["epochs"])
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(epochs, 1), eta_min=float(tcfg["lr"]) * 0.05)
    start_epoch, history, best = 0, [], {"val_ade": float("inf"), "epoch": -1}
    out = ensure_out_dir(out)
    last_path, best_path = out / "last.pt", out / "best.pt"
    if resume:
        start_epoch, history, best, rng = _resume(last_path, model, opt, sched)
        log(f"resumed from {last_path} at epoch {start_epoch}")
    guard = _FiniteGuard(model, last_path, start_epoch - 1)

    def save(path: Path, epoch: int, with_state: bool) -> None:
        guard.check_weights(epoch)  # never a checkpoint of NaN weights
        extra = {"obs_len": obs, "pred_len": pred, "fps": 2.5, "units": "metres", "epoch": epoch, "best": best,
                 "data_counts": data["counts"]}
        if with_state:
            extra["train_state"] = {"optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                                    "torch_rng": torch.get_rng_state(), "numpy_rng": rng.bit_generator.state,
                                    "history": history}
        _save(path, model, cfg, history[-1] if history else None, extra)
        if with_state:
            guard.saved_epoch = epoch

    loss_fn = make_loss(str(tcfg["loss"]))
    select = str(tcfg["select"])
    if select not in ("ade", "ratio"):
        raise SafelandError(f"train.select must be 'ade' or 'ratio', got {select!r}")
    bs = int(tcfg["batch_size"])
    tf = float(tcfg["teacher_forcing"])
    t0 = time.time()
    stopped_early = False
    for epoch in range(start_epoch, epochs):
        model.train()
        perm = rng.permutation(len(train_rel))
        total, nb = 0.0, 0
        bar = tqdm(range(0, len(perm), bs), desc=f"epoch {epoch + 1}/{epochs}", disable=not progress,
                   leave=False)
        for i in bar:
            batch, nbr = augment(torch.from_numpy(train_rel[perm[i:i + bs]]),
                                 None if train_nbr is None else torch.from_numpy(train_nbr[perm[i:i + bs]]),
                                 tcfg, rng, obs=obs)
            pred_rel = model(batch[:, :obs], pred, future_rel=batch[:, obs:], teacher_forcing=tf, nbr_rel=nbr)
            loss = loss_fn(pred_rel, batch[:, obs:])
            if not torch.isfinite(loss.detach()):
                raise guard.error(f"the training loss ({loss.item()})", epoch)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), float(tcfg["grad_clip"]))
            opt.step()
            total += loss.item()
            nb += 1
            if nb % 20 == 0:
                bar.set_postfix(mse=f"{total / nb:.4f}")
        sched.step()
        guard.check_weights(epoch)
        v_ade, v_fde, p = _evaluate_m(model, val_rel, obs, pred, val_nbr=val_nbr)
        if not np.isfinite(v_ade):
            raise guard.error(f"the validation ADE ({v_ade})", epoch)
        sc = val_scores(p, val_rel, obs, data["val_source"])
        history.append({"epoch": epoch, "train_loss": total / max(nb, 1), **sc, "seconds": round(time.time() - t0, 1)})
        score = v_ade if select == "ade" else sc["ratio"]
        if score < best.get("score", best["val_ade"]):
            best = {"val_ade": v_ade, "val_fde": v_fde, "epoch": epoch, "select": select, "score": score}
            save(best_path, epoch, with_state=False)
        save(last_path, epoch, with_state=True)
        per = ", ".join(f"{k[:-10]} {sc[k]:.3f}" for k in sc if k.endswith("_ade_ratio"))
        log(f"epoch {epoch + 1}/{epochs}: train loss ({tcfg['loss']}) {total / max(nb, 1):.4f}, "
            f"val ADE/FDE {v_ade:.3f}/{v_fde:.3f} m (CV {cv_ade:.3f}/{cv_fde:.3f}; ADE/CV {per}), "
            f"{time.time() - t0:.0f} s")
        if (time.time() - t0) / 60.0 > float(tcfg["max_minutes"]) and epoch + 1 < epochs:
            log(f"stopping after {tcfg['max_minutes']} minutes (train.max_minutes); --resume continues")
            stopped_early = True
            break
    v_ade, v_fde, p, sigma = _write_final_model(out, best_path, model, cfg, val_rel, obs, pred, val_nbr, data)
    summary = {"out_dir": str(out), "epochs_done": len(history), "stopped_early": stopped_early, "best": best,
               "val_ade_m": v_ade, "val_fde_m": v_fde, "val_cv_ade_m": cv_ade, "val_cv_fde_m": cv_fde,
               "val": val_scores(p, val_rel, obs, data["val_source"]),
               "sigma_m": [round(float(s), 4) for s in sigma], "counts": data["counts"],
               "n_params": int(sum(p.numel() for p in model.parameters())), "history": history}
    write_json(out / "summary.json", summary)
    return summary


def _save(path: Path, model, cfg: dict, metrics: dict | None, extra: dict) -> None:
    """A forecaster checkpoint in the one safeland format (`safeland.models.save_checkpoint`)."""
    from safeland.models.checkpoint import save_checkpoint

    save_checkpoint(path, model, config=cfg, metrics=metrics, extra=extra)


def _resume(last_path: Path, model, opt, sched):
    """Restore model, optimiser, scheduler and RNGs from last.pt; returns (next epoch, history, best, rng)."""
    import torch

    from safeland.models.checkpoint import load_weights, read_checkpoint

    ck = read_checkpoint(last_path)
    ts = (ck.get("extra") or {}).get("train_state")
    if ts is None:
        raise SafelandError(f"{last_path}: holds no training state to resume from")
    load_weights(model, ck, f"{last_path}: its weights do not fit the config's model")
    opt.load_state_dict(ts["optimizer"])
    sched.load_state_dict(ts["scheduler"])
    torch.set_rng_state(ts["torch_rng"])
    rng = np.random.default_rng()
    rng.bit_generator.state = ts["numpy_rng"]
    return ck["extra"]["epoch"] + 1, ts["history"], ck["extra"]["best"], rng


def _write_final_model(out: Path, best_path: Path, model, cfg: dict, val_rel, obs: int, pred: int, val_nbr, data):
    """model.pt: the best epoch's weights with the per-step sigma of their validation residuals. Returns
    (val ADE, val FDE, predictions, sigma)."""
    from safeland.models.checkpoint import load_weights, read_checkpoint

    ck = read_checkpoint(best_path)
    load_weights(model, ck, f"{best_path}: its weights do not fit the config's model")
    v_ade, v_fde, p = _evaluate_m(model, val_rel, obs, pred, val_nbr=val_nbr)
    extra = dict(ck["extra"])
    extra.update(calibration(p, val_rel, obs, data["val_source"]))
    _save(out / "model.pt", model, cfg, ck.get("metrics"), extra)
    return v_ade, v_fde, p, np.asarray(extra["sigma_m"])


def build_ensemble(members: list[str | os.PathLike], out: str | os.PathLike, log=print) -> dict:
    """Write one checkpoint holding several trained models whose predictions are averaged (`members`).

    The members must share the window (obs/pred) and the model section. The ensemble's sigma comes from its
    own residuals on the validation windows of the first member's config (so the members should have been
    trained with the same data section, e.g. the same config with different train.seed).

    Returns:
        summary dict: the members' and the ensemble's validation scores (see `val_scores`).
    """
    import torch

    from safeland.models.seq2seq import ENSEMBLE_NAME, Seq2SeqEnsemble

    from safeland.dynamic.forecast.seq2seq import forecast_extra, model_config
    from safeland.models.checkpoint import model_from_checkpoint, read_checkpoint

    if len(members) < 2:
        raise SafelandError(f"an ensemble needs at least two member checkpoints, got {len(members)}")
    cks = [read_checkpoint(m) for m in members]
    first = cks[0]
    window = [(forecast_extra(ck)["obs_len"], ck["extra"]["pred_len"], model_config(ck)) for ck in cks]
    for m, ck, w in zip(members, cks, window):
        if ck["spec"]["name"] == ENSEMBLE_NAME:
            raise SafelandError(f"{m}: is already an ensemble; pass single-model checkpoints (model.pt)")
        if w != window[0]:
            raise SafelandError(f"{m}: its window or model section differs from {members[0]}; ensemble members "
                                "must share obs, pred and model")
    cfg = first["config"]
    obs, pred = int(first["extra"]["obs_len"]), int(first["extra"]["pred_len"])
    data = build_windows(cfg)
    val_rel = data["val"] - data["val"][:, obs - 1:obs]
    nets = [model_from_checkpoint(ck) for ck in cks]
    scores = [val_scores(_evaluate_m(net, val_rel, obs, pred, val_nbr=data.get("val_nbr"))[2], val_rel, obs,
                         data["val_source"]) for net in nets]
    # the first member's window and config (its data section gives the validation windows), no epoch
    extra = {k: v for k, v in first["extra"].items() if k in ("obs_len", "pred_len", "fps", "units", "data_counts")}
    extra["member_paths"] = [str(m) for m in members]
    extra["member_epochs"] = [ck["extra"].get("epoch") for ck in cks]
    extra["member_seeds"] = [(ck.get("config") or {}).get("train", {}).get("seed") for ck in cks]
    torch.set_num_threads(int(cfg["train"].get("threads", 1)))
    ensemble = Seq2SeqEnsemble(nets)
    _, _, p = _evaluate_m(ensemble, val_rel, obs, pred, val_nbr=data.get("val_nbr"))
    extra.update(calibration(p, val_rel, obs, data["val_source"]))
    extra["sigma_source"] = "the ensemble's " + extra["sigma_source"]
    _save(Path(out), ensemble, cfg, None, extra)
    summary = {"out": str(out), "members": [str(m) for m in members], "member_val": scores,
               "val": val_scores(p, val_rel, obs, data["val_source"]),
               "sigma_m": [round(float(s), 4) for s in extra["sigma_m"]]}
    member_ade = ", ".join(f"{s['val_ade_m']:.3f}" for s in scores)
    log(f"ensemble of {len(members)}: val ADE/FDE {summary['val']['val_ade_m']:.3f}/"
        f"{summary['val']['val_fde_m']:.3f} m (members' ADE {member_ade})")
    return summary
