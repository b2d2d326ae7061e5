"""The one config loader of `safeland train`: a YAML file (with its `base:` configs) merged over the defaults
of its `task` ("safety", "detect" or "forecast"), `--set` overrides applied, every key checked against the
task's schema (`SETTING_TYPES` and `SETTING_RANGES` here, `FORECAST_TYPES` and its `SETTING_RANGES` in
safeland.training.forecast)."""

from __future__ import annotations

import os

from safeland.errors import SafelandError
from safeland.io import deep_merge, read_yaml_config
from safeland.training.forecast import FORECAST_DEFAULTS, check_config
from safeland.training.settings import (ANY, BOOL, KWARGS, NAME, SIZE_PX, STRING, STRINGS, Entries, apply_overrides,
                                        check_schema, config_error, number_range_pair, one_of, optional, shown)

DEFAULT_CONFIG: dict = {
    # "safety" (safety maps), "detect" (people and vehicles; see safeland.training.detect) or "forecast" (the
    # trajectory forecaster, whose config has its own sections: safeland.training.forecast.FORECAST_DEFAULTS)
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


TASKS = ("safety", "detect", "forecast")
DETECT_ONLY = ("data.full_frame_px", "data.ground_band_m")  # settings of task: detect alone

# A data entry's keys, as safeland.training.data (safety) and safeland.training.detect (detect) read them.
SAFETY_ENTRY = Entries(
    types={"dataset": NAME, "root": optional(STRING), "split": STRING, "scheme": STRING,
           "label_map": optional(STRING), "resize_px": SIZE_PX, "ground_scale": ANY},
    ranges={"repeat": (0, 1000, True, False), "margin_px": (0, None, False, False),
            "margin_sigma_px": (0, None, False, False), "haze_fraction": (0, 1, False, False)},
    required=("dataset",), example="{dataset: aeroscapes, root: aeroscapes, split: train}")
DETECT_ENTRY = Entries(
    types={"set": NAME, "root": optional(STRING), "split": STRING, "json": STRING, "images": optional(STRING),
           "names": optional(STRINGS), "vflip": BOOL},
    ranges={"repeat": (0, 1000, True, False), "gsd_m": ((0,), None, False, True)},  # gsd_m: metres per pixel
    required=("set",), example="{set: cats_cars, root: detection/cats_cars, split: train}")

# Every setting that is not a number of SETTING_RANGES: what it may hold (safeland.training.settings.Kind).
# With SETTING_RANGES this names every key of a safety or detect config: any other is refused.
SETTING_TYPES = {
    "task": one_of(*TASKS), "out_dir": NAME,
    "model.name": NAME, "model.kwargs": KWARGS, "loss.kwargs": KWARGS,
    "data.root": optional(STRING), "data.target": one_of("ranks", "scores"), "data.resize_px": SIZE_PX,
    "data.augment": BOOL, "data.ground_scale": ANY,  # checked by check_ground_scale below
    "data.train": SAFETY_ENTRY, "data.val": SAFETY_ENTRY,
    "train.optimizer": one_of("adam", "adamw", fold_case=True), "train.monitor": NAME,
    "train.freeze": optional(STRINGS), "train.init_keep": optional(STRINGS), "train.save_half_best": BOOL,
    "train.init_from": optional(STRING),
}


def task_schema(task: str) -> tuple[dict, dict]:
    """(types, ranges) of a safety or detect config."""
    if task == "detect":
        # data.ground_band_m: the (finest, coarsest) ground resolution of training crops, checked further by
        # DetectionTrainSet
        return {**SETTING_TYPES, "data.train": DETECT_ENTRY, "data.val": DETECT_ENTRY,
                "data.ground_band_m": number_range_pair(0)}, SETTING_RANGES
    return SETTING_TYPES, {k: v for k, v in SETTING_RANGES.items() if k not in DETECT_ONLY}


def monitors(task: str, levels: int) -> tuple[str, ...]:
    """The validation figures `train.monitor` may name for a task (safeland.training.loop: `_monitor_value`)."""
    from safeland.types import RANK_NAMES

    if task == "detect":
        return ("map50", "map50_95")
    ranks = RANK_NAMES if levels == len(RANK_NAMES) else tuple(f"rank_{k}" for k in range(levels))
    return ("miou", "acc", "dice", "mse", "mae") + tuple(f"amse_{r}" for r in (*ranks, "total"))


def _take_base(cfg: dict, source: str) -> dict:
    """Drop a `base: null` (read_yaml_config follows and removes every other base); refuse anything else."""
    base = cfg.pop("base", None)
    if base is not None:
        raise config_error(source, f"base must be the path of another config file, got {shown(base)}")
    if isinstance(cfg.get("out_dir"), int) and not isinstance(cfg["out_dir"], bool):
        cfg["out_dir"] = str(cfg["out_dir"])  # --out 2024 reads as a YAML number
    return cfg


def _check_task_fits_model(cfg: dict, task: str, source: str) -> None:
    """Refuse a detector under task: safety or a safety model under task: detect (as the loop does)."""
    from safeland.models.zoo import MODELS

    model = cfg.get("model")
    cls = MODELS.get(model.get("name")) if isinstance(model, dict) and isinstance(model.get("name"), str) else None
    if cls is not None and (task == "detect") != (getattr(cls, "output_kind", None) == "detections"):
        raise SafelandError(f"{source}: task {task!r} does not fit model {model['name']!r}: use task: detect with a "
                            "detector (centernet) and task: safety with a safety model")


def load_config(path: str | os.PathLike | None, overrides: list[str] | None = None, *,
                default_task: str = "safety") -> dict:
    """Read a YAML config (following its `base:` configs), merge it over the defaults of its `task`, apply
    `key.sub=value` overrides, check every key against the task's schema.

    `task` (default `default_task`) picks the stack: "safety" and "detect" merge over `DEFAULT_CONFIG` and are
    checked against `SETTING_TYPES` and `SETTING_RANGES` (`task_schema`), "forecast" over
    `safeland.training.forecast.FORECAST_DEFAULTS` (checked by its `check_config`). An unknown key, a section
    that is not a mapping, a value of the wrong type or out of range: one SafelandError naming the file and
    the key.
    """
    user = {} if path is None else read_yaml_config(path, "configs/default.yaml", "model, data, train")
    source = "the config" if path is None else str(path)
    task = apply_overrides(user, overrides).get("task", default_task)
    if task not in TASKS:
        raise config_error(source, f"task must be one of {', '.join(TASKS)}, got {shown(task)}")
    defaults = FORECAST_DEFAULTS if task == "forecast" else DEFAULT_CONFIG
    for section, value in user.items():  # before --set could hide it under a mapping of its own
        if isinstance(defaults.get(section), dict) and not isinstance(value, dict):
            raise config_error(source, f"{section} must be a mapping of settings, got {shown(value)}")
    if task == "forecast":
        cfg = _take_base(apply_overrides(deep_merge(FORECAST_DEFAULTS, user), overrides), source)
        return check_config(cfg, source=source)
    cfg = _take_base(apply_overrides(deep_merge({**DEFAULT_CONFIG, "task": task}, user), overrides), source)
    try:
        check_schema(cfg, *task_schema(task), source=source)
    except SafelandError:
        _check_task_fits_model(cfg, task, source)  # a detect config under task: safety says so, not its keys
        raise
    for key in ("train", "val"):
        cfg["data"][key] = cfg["data"][key] or []
    for key in ("freeze", "init_keep"):
        cfg["train"][key] = cfg["train"][key] or []
    if not cfg["data"]["train"]:
        raise SafelandError(f"{source} lists no training data: add entries under data.train")
    allowed = monitors(task, cfg["data"]["levels"])
    if cfg["train"]["monitor"] not in allowed:
        raise config_error(source, f"train.monitor must be one of {', '.join(allowed)} for task {task}, got "
                                   f"{shown(cfg['train']['monitor'])}")
    if task == "detect":  # the detector's own sizes where the config leaves them null
        from safeland.training.detect import DETECT_DEFAULTS

        cfg["data"].update({k: v for k, v in DETECT_DEFAULTS.items() if cfg["data"].get(k) is None})
    sigmas = [cfg["data"]["margin_sigma_px"]] + [e.get("margin_sigma_px", 0) for e in cfg["data"]["train"]]
    if any(sg for sg in sigmas) and cfg["data"]["target"] != "scores":
        raise SafelandError("data.margin_sigma_px (the Ch. 3 Gaussian margin) applies to score targets only: "
                            "set data.target: scores (a regression model) or use data.margin_px for ranks")
    scales = [("data.ground_scale", cfg["data"].get("ground_scale"))] + \
        [(f"data.train[{i}].ground_scale", e["ground_scale"]) for i, e in enumerate(cfg["data"]["train"])
         if "ground_scale" in e]
    if any(v is not None for _, v in scales):
        from safeland.training.datasets.torch_dataset import check_ground_scale

        for where, value in scales:
            try:
                check_ground_scale(value)
            except SafelandError as exc:
                raise SafelandError(f"{source}: {where}: {exc}") from None
        if cfg["data"].get("crop_px") is None and task == "safety":
            raise SafelandError(f"{source}: data.ground_scale needs data.crop_px (rescaled images differ in size "
                                "until they are cropped)")
    return cfg
