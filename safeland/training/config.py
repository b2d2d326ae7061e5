"""The one config loader of `safeland train`: a YAML file (with its `base:` configs) merged over the defaults
of its `task` ("safety", "detect" or "forecast"), `--set` overrides applied, every setting checked."""

from __future__ import annotations

import os

from safeland.errors import SafelandError, one_line
from safeland.io import deep_merge, read_yaml_config
from safeland.training.forecast import FORECAST_DEFAULTS, check_config
from safeland.training.settings import apply_overrides, check_settings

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


def load_config(path: str | os.PathLike | None, overrides: list[str] | None = None, *,
                default_task: str = "safety") -> dict:
    """Read a YAML config (following its `base:` configs), merge it over the defaults of its `task`, apply
    `key.sub=value` overrides, check the main keys.

    `task` (default `default_task`) picks the stack: "safety" and "detect" merge over `DEFAULT_CONFIG`,
    "forecast" over `safeland.training.forecast.FORECAST_DEFAULTS` (checked by its `check_config`).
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
