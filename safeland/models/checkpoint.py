"""Self-describing checkpoints: a file alone rebuilds the model.

Format (a dict saved with torch.save, loadable with `weights_only=True`):
    {"format": "safeland-checkpoint", "version": 1, "spec": {"name", "kwargs"}, "state_dict",
     "output_kind", "levels", "input_mode", "normalization", "label_scale", "config", "metrics",
     "dtype": "float16"|"float32", "extra": {...}}
`label_scale` names the target scale the model was trained on: "ranks5" (the 5 ordinal ranks, Ch. 4) or
"grades3" (the 3-grade continuous score, Ch. 3); None for a trajectory forecaster (`output_kind` "trajectory",
whose window, units and calibrated sigma travel in `extra`, see `safeland.dynamic.forecast.seq2seq`). `config` and
`metrics` must hold only plain Python values (dict, list, str, number, bool, None), which is what makes the file
safe to load.

Every checkpoint the project reads goes through `read_checkpoint` (`torch.load(..., weights_only=True)`: no
pickled code runs). Forecast checkpoints of the older format "safeland-forecast-seq2seq/1" are converted on
reading (`upgrade_legacy_checkpoint` below), so earlier runs stay usable.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from safeland.errors import SafelandError
from safeland.io import WEIGHTS_DIR, atomic_path, read_torch_file
from safeland.models.seq2seq import ENSEMBLE_NAME, MODEL_DEFAULTS, MODEL_KEYS, MODEL_NAME, build_model
from safeland.models.zoo import MODELS, create_model

FORMAT = "safeland-checkpoint"
VERSION = 1
LEGACY_FORECAST_FORMAT = "safeland-forecast-seq2seq/1"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "default.pt"


def save_checkpoint(path: str | os.PathLike, model: nn.Module, *, config: dict | None = None,
                    metrics: dict | None = None, label_scale: str | None = None, extra: dict | None = None,
                    half: bool = False) -> Path:
    """Write `model` to `path` atomically.

    Args:
        path: destination file (.pt).
        model: a safeland model (has `spec`, `output_kind`, `levels`, `input_mode`, `normalization`).
        config: training configuration (plain values).
        metrics: evaluation figures (plain values).
        label_scale: "ranks5" or "grades3"; default from the output kind (score -> grades3, else ranks5).
        extra: anything else to keep (plain values), e.g. epoch, optimizer state for resuming.
        half: store floating-point tensors as float16 (halves the size; loads back as float32).

    Returns:
        The path written.
    """
    # DistributedDataParallel keeps the real module in .module, torch.compile in ._orig_mod
    model = getattr(model, "module", model)
    model = getattr(model, "_orig_mod", model)
    for attr in ("spec", "output_kind", "levels", "input_mode"):
        if not hasattr(model, attr):
            raise SafelandError(f"save_checkpoint: the model has no '{attr}'; build it with create_model()")
    state = {}
    for k, v in model.state_dict().items():
        v = v.detach().cpu()
        state[k] = v.half() if (half and v.is_floating_point()) else v.clone()
    if label_scale is None and model.output_kind != "trajectory":  # a forecaster has no label scale
        label_scale = "grades3" if model.output_kind == "score" else "ranks5"
    ckpt = {
        "format": FORMAT,
        "version": VERSION,
        "spec": model.spec,
        "state_dict": state,
        "output_kind": model.output_kind,
        "levels": int(model.levels),
        "input_mode": model.input_mode,
        "normalization": getattr(model, "normalization", None),
        "label_scale": label_scale,
        "config": config,
        "metrics": metrics,
        "dtype": "float16" if half else "float32",
        "extra": extra,
    }
    with atomic_path(path) as tmp:
        torch.save(ckpt, tmp)
    return Path(path)


def read_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a checkpoint dict (no model built). `path` may be "default".

    Raises:
        SafelandError: missing, unreadable, or not a safeland checkpoint.
    """
    p = DEFAULT_WEIGHTS if str(path) == "default" else Path(path)
    if not p.is_file():
        if str(path) == "default":
            raise SafelandError(f"the shipped default model {p} is missing from this install; reinstall "
                                "safeland or give the path of a checkpoint")
        raise SafelandError(f"{p}: no such checkpoint file; check the path")
    ckpt = read_torch_file(p, "re-save it with safeland.models.save_checkpoint or re-download it")
    if isinstance(ckpt, dict) and ckpt.get("format") == LEGACY_FORECAST_FORMAT:
        ckpt = upgrade_legacy_checkpoint(ckpt, source=str(p))
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise SafelandError(f"{p}: not a safeland checkpoint (no format '{FORMAT}'); save models with "
                            "safeland.models.save_checkpoint")
    if ckpt.get("version") != VERSION:
        raise SafelandError(f"{p}: checkpoint version {ckpt.get('version')} is not supported (expected "
                            f"{VERSION}); upgrade safeland")
    for key in ("spec", "state_dict"):
        if key not in ckpt:
            raise SafelandError(f"{p}: checkpoint lacks '{key}'; it is incomplete")
    ckpt["path"] = str(p)
    return ckpt


def load_weights(model: nn.Module, ckpt: dict, error_prefix: str) -> None:
    """Copy a checkpoint's weights (float16 or float32) and input normalisation into a built model.

    Raises:
        SafelandError: `error_prefix` + the first line of PyTorch's mismatch message.
    """
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in ckpt["state_dict"].items()}
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0][:200]
        raise SafelandError(f"{error_prefix} ({first})") from None
    if ckpt.get("normalization") and hasattr(model, "set_normalization"):
        # the file, not today's code defaults, says how inputs were normalised in training
        model.set_normalization(ckpt["normalization"])


def load_model(path: str | os.PathLike = "default", *, return_checkpoint: bool = False):
    """Rebuild a model from a checkpoint file alone, in eval mode and float32.

    Args:
        path: a checkpoint path, or "default" for the shipped `safeland/weights/default.pt`.
        return_checkpoint: also return the checkpoint dict (config, metrics, label_scale, ...).

    Raises:
        SafelandError: missing/corrupt file, unknown architecture, or weights that do not fit it.
    """
    ckpt = read_checkpoint(path)
    model = model_from_checkpoint(ckpt)
    return (model, ckpt) if return_checkpoint else model


def model_from_checkpoint(ckpt: dict) -> nn.Module:
    """Build the model a checkpoint dict (from `read_checkpoint`) describes and load its weights: eval mode,
    float32.

    Raises:
        SafelandError: unknown architecture, or weights that do not fit it.
    """
    spec = ckpt["spec"]
    if not isinstance(spec, dict) or "name" not in spec:
        raise SafelandError(f"{ckpt.get('path', 'checkpoint')}: checkpoint spec is malformed")
    kwargs = dict(spec.get("kwargs") or {})
    if _takes_pretrained(spec["name"]):
        kwargs["pretrained"] = False  # the state_dict carries every weight; never read the ImageNet file here
    model = create_model(spec["name"], **kwargs)
    load_weights(model, ckpt, f"{ckpt.get('path', 'checkpoint')}: weights do not fit the '{spec['name']}' "
                              "architecture")
    return model.float().eval()


def _takes_pretrained(name: str) -> bool:
    """Whether the registered model `name` has a `pretrained` argument (image encoders; not the forecaster)."""
    import inspect

    build = MODELS.get(name)
    if build is None:
        return True  # create_model reports the unknown name
    params = inspect.signature(build).parameters
    return "pretrained" in params or any(p.kind is p.VAR_KEYWORD for p in params.values())


# Entries of the older forecast format that were neither weights nor the network's arguments; they move to
# `extra` (the training state of a last.pt to `extra.train_state`).
_LEGACY_EXTRA = ("obs_len", "pred_len", "fps", "units", "epoch", "best", "data_counts", "sigma_m",
                 "sigma_m_by_speed", "sigma_speed_edges_m", "sigma_source", "member_paths", "member_epochs",
                 "member_seeds")
_LEGACY_TRAIN_STATE = ("optimizer", "scheduler", "torch_rng", "numpy_rng", "history")


def upgrade_legacy_checkpoint(old: dict, source: str = "checkpoint") -> dict:
    """A checkpoint of the older format "safeland-forecast-seq2seq/1" (already read with weights_only=True) as
    a safeland checkpoint: the same weights, window, sigma and config, nothing recomputed.

    Raises:
        SafelandError: the old file lacks its model section or weights.
    """
    if not isinstance(old.get("model"), dict) or not ("state_dict" in old or "members" in old):
        raise SafelandError(f"{source}: an old-format forecast checkpoint without its model section or weights")
    net = {**MODEL_DEFAULTS, **{k: old["model"][k] for k in MODEL_KEYS if k in old["model"]}}
    net = build_model(net).spec["kwargs"]  # the arguments as the network records them
    if "members" in old:
        spec = {"name": ENSEMBLE_NAME, "kwargs": {"n_members": len(old["members"]), "member": net}}
        state = {f"members.{i}.{k}": v for i, sd in enumerate(old["members"]) for k, v in sd.items()}
    else:
        spec, state = {"name": MODEL_NAME, "kwargs": net}, dict(old["state_dict"])
    extra = {k: old[k] for k in _LEGACY_EXTRA if k in old}
    if all(k in old for k in _LEGACY_TRAIN_STATE):
        extra["train_state"] = {k: old[k] for k in _LEGACY_TRAIN_STATE}
    config = old.get("config")
    if isinstance(config, dict):
        config = {"task": "forecast", **{("out_dir" if k == "out" else k): v for k, v in config.items()}}
    return {"format": FORMAT, "version": VERSION, "spec": spec, "state_dict": state, "output_kind": "trajectory",
            "levels": 0, "input_mode": "tracks", "normalization": None, "label_scale": None, "config": config,
            "metrics": None, "dtype": "float32", "extra": extra}
