"""One readable training loop for every safety model, driven by a YAML config.

    safeland train configs/default.yaml --set train.epochs=3 --set out_dir=runs/try
    safeland train configs/default.yaml --resume            # continue runs/<...>/last.pt after an interruption
    torchrun --nproc_per_node 2 -m safeland train CONFIG    # data-parallel (gloo on CPU, nccl on GPUs)

The config (see `DEFAULT_CONFIG` and configs/default.yaml) names the model, the loss, the datasets (mixed
from several readers, each with its own label map) and the optimiser. Each epoch visits a seeded
permutation of the training samples; the permutation depends only on (seed, epoch), so a resumed run
replays the same order and skips the batches already done. `last.pt` (model, optimiser, scheduler,
epoch/step, RNG states) is written atomically every `train.ckpt_every_steps` steps and at the end of each
epoch; `best.pt` whenever the validation monitor improves. Both are ordinary safeland checkpoints that
`safeland.models.load_model` rebuilds; `last.pt` carries the resume state in its `extra` entry.

Determinism: with `num_workers: 0` a resumed run continues with the RNG states saved at the checkpoint and
reproduces the uninterrupted run (tested). With workers, each worker is seeded from (seed, epoch, rank, worker),
so runs are repeatable too, but a resume restarts the augmentation streams of the interrupted epoch.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import yaml

from safeland.errors import SafelandError, one_line
from safeland.io import atomic_path, deep_merge, ensure_out_dir, read_yaml_config

DEFAULT_CONFIG: dict = {
    # "safety" (safety maps), "detect" (people and vehicles; see safeland.detect.training) or "forecast" (the
    # trajectory forecaster, whose config has its own sections: safeland.forecast.train.FORECAST_DEFAULTS)
    "task": "safety",
    "seed": 0,
    "out_dir": "runs/default",
    "model": {"name": "or-slznet", "kwargs": {}},
    "loss": {"kwargs": {}},
    "data": {
        "root": None,  # folder that holds the datasets; None = $SAFELAND_DATA or ../shared/data
        "levels": 5,
        "target": "ranks",  # "ranks" (ordinal / classes) or "scores" (regression)
        "resize_short_px": None,  # resize every image so its short side is this many px (aspect kept)
        "resize_px": None,  # or a fixed [h, w] for every image (an entry may set its own); None = native
        "crop_px": None,  # random square crops for training, None = whole (resized) images
        "augment": True,
        "margin_px": 0,  # Ch. 4 band around very unsafe pixels (ranks and scores)
        "margin_sigma_px": 0,  # Ch. 3 Gaussian margin, std in original mask pixels (target "scores" only)
        "haze_fraction": 0.0,
        # Ground-scale augmentation of training items: [lo, hi] factors of the native ground scale, drawn
        # log-uniformly per item after resizing (e.g. [0.25, 2.0]: 4x the altitude to twice as close); needs
        # crop_px. None = off. See SafetyDataset(ground_scale=...) and docs/training.md.
        "ground_scale": None,
        "train": [],  # list of {dataset, root, split, scheme, label_map, repeat}
        "val": [],
    },
    "train": {
        "epochs": 10,
        "batch_size": 8,
        "optimizer": "adamw",  # adam | adamw
        "lr": 5.0e-4,
        "weight_decay": 1.0e-4,
        "plateau": {"factor": 0.1, "patience": 4, "min_lr": 1.0e-7},  # thesis Ch. 3
        "monitor": "miou",  # validation key; higher is better (mIoU) unless it ends in "loss"/"mse"/"amse"
        "num_workers": 0,
        "steps_per_epoch": None,  # None = one pass over the training samples
        "ckpt_every_steps": 50,
        "threads": None,  # torch intra-op threads; None = leave torch's default
        "max_time_min": None,  # stop cleanly (checkpoints kept) once this wall time is used
        "grad_clip": 5.0,
        # Parameter-name prefixes to freeze (e.g. the ImageNet encoder's high-resolution stem and first
        # blocks, whose depthwise-conv backward dominates a CPU step while changing little when fine-tuned).
        "freeze": [],
        "save_half_best": False,  # also write best_fp16.pt (the shipped format)
        # Fine-tuning: start from this checkpoint's weights ("default" = the shipped model) instead of the
        # model's own initialisation. Its architecture must equal `model` (same name and kwargs shape).
        "init_from": None,
        # With init_from: parameter-name prefixes that keep the model's own initialisation instead (e.g.
        # ["rgb_encoder."]: a new ImageNet encoder under the shipped model's decoder and heads); only these
        # parts may differ in shape from the checkpoint.
        "init_keep": [],
    },
    "val": {"every_epochs": 1, "max_images": None},
}


# ----------------------------------------------------------------------------------------------- config

# Every numeric setting: (lowest, highest, integer?, None allowed?); a lowest in a 1-tuple is exclusive.
SETTING_RANGES = {
    "seed": (0, 2 ** 32 - 1, True, False),
    "data.levels": (3, 5, True, False),
    "data.resize_short_px": (32, None, True, True),
    "data.crop_px": (32, None, True, True),
    "data.full_frame_px": (32, None, True, True),  # task: detect
    "data.margin_px": (0, None, False, False),
    "data.margin_sigma_px": (0, None, False, False),
    "data.haze_fraction": (0, 1, False, False),
    "train.epochs": (1, None, True, False),
    "train.batch_size": (1, None, True, False),
    "train.lr": (0, None, False, False),  # 0: the weights stay as loaded (e.g. to check a fine-tuning start)
    "train.weight_decay": (0, None, False, False),
    "train.plateau.factor": ((0,), 1, False, False),
    "train.plateau.patience": (0, None, True, False),
    "train.plateau.min_lr": (0, None, False, False),
    "train.num_workers": (0, None, True, False),
    "train.steps_per_epoch": (1, None, True, True),
    "train.ckpt_every_steps": (1, None, True, True),
    "train.threads": (1, None, True, True),
    "train.max_time_min": ((0,), None, False, True),
    "train.grad_clip": ((0,), None, False, True),
    "val.every_epochs": (1, None, True, False),
    "val.max_images": (1, None, True, True),
}


def check_settings(cfg: dict, ranges: dict, source: str = "") -> None:
    """Raise one SafelandError naming the first setting of `ranges` (dotted keys) that is not a finite number
    in its range (a bool is not a number; a missing key is not checked)."""
    import math

    for key, (lo, hi, integer, optional) in ranges.items():
        node = cfg
        for part in key.split("."):
            node = node.get(part, KeyError) if isinstance(node, dict) else KeyError
        if node is KeyError or (node is None and optional):
            continue
        lo_open = isinstance(lo, tuple)
        lo = lo[0] if lo_open else lo
        kind = "an integer" if integer else "a number"
        want = f"{kind} {'>' if lo_open else '>='} {lo:g}" + ("" if hi is None else f" and <= {hi:g}")
        ok = (isinstance(node, int) if integer else isinstance(node, (int, float))) and not isinstance(node, bool)
        ok = ok and math.isfinite(node) and (node > lo if lo_open else node >= lo) and (hi is None or node <= hi)
        if not ok:
            raise SafelandError(f"{source}{key} must be {want}{' (or null)' if optional else ''}, got {node!r}; "
                                "fix the config or its --set")

def apply_overrides(config: dict, overrides: list[str] | None) -> dict:
    """Apply `key.sub=value` overrides (values parsed as YAML: numbers, booleans, lists, null)."""
    config = copy.deepcopy(config)
    for item in overrides or []:
        if "=" not in item:
            raise SafelandError(f"--set {item!r}: expected KEY=VALUE, e.g. --set train.epochs=3")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise SafelandError(f"--set {item!r}: the value is not valid YAML") from None
        node = config
        parts = key.strip().split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                node[p] = {}
            node = node[p]
        node[parts[-1]] = value
    return config


TASKS = ("safety", "detect", "forecast")


def load_config(path: str | os.PathLike | None, overrides: list[str] | None = None, *,
                default_task: str = "safety") -> dict:
    """Read a YAML config (following its `base:` configs), merge it over the defaults of its `task`, apply
    `key.sub=value` overrides, check the main keys.

    `task` (default `default_task`) picks the stack: "safety" and "detect" merge over `DEFAULT_CONFIG`,
    "forecast" over `safeland.forecast.train.FORECAST_DEFAULTS` (checked by its `check_config`).
    """
    user = {} if path is None else read_yaml_config(path, "configs/default.yaml", "model, data, train")
    source = "the config" if path is None else str(path)
    for section, value in user.items():
        if isinstance(DEFAULT_CONFIG.get(section), dict) and not isinstance(value, dict):
            raise SafelandError(f"{source}: '{section}' must be a mapping of settings, got {one_line(value, 40)!r}")
    task = apply_overrides(user, overrides).get("task", default_task)
    if task not in TASKS:
        raise SafelandError(f"{source}: task must be one of {', '.join(TASKS)}, got {task!r}")
    if task == "forecast":
        from safeland.forecast.train import FORECAST_DEFAULTS, check_config

        return check_config(apply_overrides(deep_merge(FORECAST_DEFAULTS, user), overrides), source=source)
    cfg = apply_overrides(deep_merge({**DEFAULT_CONFIG, "task": task}, user), overrides)
    entries = cfg["data"].get("train")
    if not entries:
        raise SafelandError(f"{source} lists no training data: add entries under data.train")
    for key in ("train", "val"):
        entries = cfg["data"].get(key) or []
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            raise SafelandError(f"{source}: data.{key} must be a list of {{dataset, root, ...}} entries")
    check_settings(cfg, SETTING_RANGES, source=f"{source}: ")
    sigmas = [cfg["data"]["margin_sigma_px"]] + [e.get("margin_sigma_px", 0) for e in cfg["data"]["train"]]
    if any(sg for sg in sigmas) and cfg["data"]["target"] != "scores":
        raise SafelandError("data.margin_sigma_px (the Ch. 3 Gaussian margin) applies to score targets only: "
                            "set data.target: scores (a regression model) or use data.margin_px for ranks")
    scales = [("data.ground_scale", cfg["data"].get("ground_scale"))] + \
        [(f"data.train entry {e.get('dataset')}: ground_scale", e["ground_scale"]) for e in cfg["data"]["train"]
         if "ground_scale" in e]
    if any(v is not None for _, v in scales):
        from safeland.datasets.torch_dataset import check_ground_scale

        for where, value in scales:
            try:
                check_ground_scale(value)
            except SafelandError as exc:
                raise SafelandError(f"{source}: {where}: {exc}") from None
        if cfg["data"].get("crop_px") is None and task == "safety":
            raise SafelandError(f"{source}: data.ground_scale needs data.crop_px (rescaled images differ in size "
                                "until they are cropped)")
    return cfg


def data_root(cfg: dict) -> Path:
    """Folder holding the datasets: data.root, else $SAFELAND_DATA, else ../shared/data."""
    root = cfg["data"].get("root") or os.environ.get("SAFELAND_DATA") or "../shared/data"
    return Path(root)


# ------------------------------------------------------------------------------------------------ data

def build_dataset(cfg: dict, entries: list[dict], *, training: bool, with_dfi: bool, seed_offset: int = 0):
    """A torch ConcatDataset over the config entries (each: dataset, root, split, label_map, repeat).

    Training sets use random crops, augmentation and haze from the config; validation sets are resized only.
    """
    import torch.utils.data as tud

    from safeland.datasets import SafetyDataset, create_reader
    from safeland.labels import get_label_map

    d = cfg["data"]
    parts = []
    for i, e in enumerate(entries):
        if "dataset" not in e:
            raise SafelandError(f"data entry {e!r} needs a 'dataset' name (e.g. aeroscapes)")
        root = Path(e.get("root") or e["dataset"])
        if not root.is_absolute():
            root = data_root(cfg) / root
        samples = create_reader(e["dataset"], root).samples(e.get("split", "train"),
                                                            scheme=e.get("scheme", "sequence"))
        if not samples:
            raise SafelandError(f"{root}: no samples for split {e.get('split', 'train')!r} of {e['dataset']}")
        label_map = get_label_map(e.get("label_map") or e["dataset"])
        resize = e.get("resize_px") or d.get("resize_px")
        if resize is None and d.get("resize_short_px"):
            resize = short_side_size(samples[0].image_path, int(d["resize_short_px"]))
        ds = SafetyDataset(
            samples, label_map, levels=d["levels"], target=d["target"] if training else "ranks",
            with_dfi=with_dfi, crop_px=d["crop_px"] if training else None, resize_px=resize,
            augment=bool(d["augment"]) and training, haze_fraction=float(e.get("haze_fraction", d["haze_fraction"]))
            if training else float(e.get("haze_fraction", 0.0)),
            margin_px=int(e.get("margin_px", d["margin_px"])),
            margin_sigma_px=float(e.get("margin_sigma_px", d["margin_sigma_px"])) if training else 0.0,
            seed=int(cfg["seed"]) + 1000 * i + seed_offset,
            ground_scale=e.get("ground_scale", d.get("ground_scale")) if training else None)
        parts.extend([ds] * int(e.get("repeat", 1)))
    return tud.ConcatDataset(parts)


def short_side_size(image_path, short_px: int) -> tuple[int, int]:
    """(h, w) that gives an image of this file a short side of `short_px` (aspect kept, rounded to 8 px)."""
    from PIL import Image

    try:
        with Image.open(image_path) as im:
            w, h = im.size
    except OSError as exc:
        raise SafelandError(f"{image_path}: cannot read the image size ({exc})") from None
    s = short_px / min(h, w)
    return max(8, int(round(h * s / 8)) * 8), max(8, int(round(w * s / 8)) * 8)


def set_epoch(dataset, epoch: int) -> None:
    """Tell every part of a (Concat)Dataset which epoch runs (their augmentation streams depend on it)."""
    for ds in getattr(dataset, "datasets", [dataset]):
        if hasattr(ds, "set_epoch"):
            ds.set_epoch(epoch)


def collate(items: list[dict]) -> dict:
    """Stack sample dicts; tensors are stacked, other values (ids) kept as lists."""
    import torch

    out: dict = {}
    for k in items[0]:
        vals = [it[k] for it in items]
        if isinstance(vals[0], torch.Tensor):
            out[k] = torch.stack(vals)
        elif isinstance(vals[0], np.ndarray):
            out[k] = torch.stack([torch.from_numpy(np.ascontiguousarray(v)) for v in vals])
        else:
            out[k] = vals
    return out


def epoch_order(n: int, seed: int, epoch: int) -> np.ndarray:
    """The sample order of one epoch: a permutation that depends only on (seed, epoch)."""
    return np.random.default_rng([int(seed), int(epoch)]).permutation(n)


def pad_to_multiple(x, multiple: int = 32):
    """Pad a (B,C,H,W) tensor on the bottom/right by reflection to multiples of `multiple`."""
    import torch.nn.functional as F

    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph == 0 and pw == 0:
        return x
    mode = "reflect" if (ph < h and pw < w) else "replicate"
    return F.pad(x, (0, pw, 0, ph), mode=mode)


# ------------------------------------------------------------------------------------------------ loop

def train(cfg: dict, *, resume: bool = False, stop_after_steps: int | None = None, quiet: bool = False,
          overwrite: bool = False) -> dict:
    """Train a model as the config says; returns a summary (best metric, steps, paths).

    Dispatches on `cfg["task"]`: "safety" and "detect" run the loop below, "forecast" the forecaster's
    (`safeland.forecast.train.train`, whose summary has its own keys: out_dir, best, val_ade_m, ...).

    Args:
        cfg: a config from `load_config`.
        resume: continue from `<out_dir>/last.pt` (model, optimiser, scheduler, epoch/step, RNG states).
        stop_after_steps: stop (as if killed) right after this global step has been checkpointed; used by
            tests to simulate an interruption mid-epoch (safety and detect only).
        quiet: no progress bars.
        overwrite: start afresh in an `out_dir` that already holds a run (its checkpoints are replaced);
            without it (and without `resume`) such a folder is refused, so no trained model is lost unasked.
    """
    if cfg.get("task") == "forecast":
        from safeland.forecast.train import train as train_forecaster

        if stop_after_steps is not None:
            raise SafelandError("stop_after_steps applies to the safety and detect tasks, not to task: forecast")
        return train_forecaster(cfg, resume=resume, progress=not quiet, overwrite=overwrite)
    import torch.distributed as dist

    from safeland.io import refuse_earlier_run

    from safeland.train_loop import Run

    out_dir = Path(cfg["out_dir"])
    refuse_earlier_run(out_dir, ("last.pt", "best.pt"), resume=resume, overwrite=overwrite)
    run = Run(cfg, resume=resume, quiet=quiet, stop_after_steps=stop_after_steps)
    if run.is_main:  # only now: a config that fails above (data, model, freeze, resume) leaves no run folder
        ensure_out_dir(out_dir)  # also removes the temporary checkpoints of a killed run
        with atomic_path(out_dir / "config.yaml") as tmp:
            tmp.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    stopped = False
    for epoch in range(run.start_epoch, int(cfg["train"]["epochs"])):
        first = run.start_batch if epoch == run.start_epoch else 0
        stopped, record = run.train_epoch(epoch, first)
        if stopped and stop_after_steps is not None:
            break
        if run.val_ds is not None and ((epoch + 1) % int(cfg["val"]["every_epochs"]) == 0 or stopped
                                       or epoch + 1 == int(cfg["train"]["epochs"])):
            run.validate(record)
        run.history.append(record)
        run.log_epoch(record)
        if stopped:  # out of time mid-epoch: last.pt already points at the next batch of this epoch
            break
        run.save_last(epoch + 1, 0)
    if run.val_ds is None and run.is_main:  # nothing to select on: the last weights are the best we know
        run.save(run.best_path)
    if run.world > 1:
        dist.barrier()
    return {"best": run.best, "monitor": run.monitor, "steps": run.step, "epochs_done": len(run.history),
            "stopped": stopped, "last": str(run.last_path), "best_path": str(run.best_path),
            "world_size": run.world, "history": run.history}
