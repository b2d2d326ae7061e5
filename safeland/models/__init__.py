"""Models (safety maps, the detector, the trajectory forecaster): a registry, losses, output decoding and
self-describing checkpoints.

    from safeland.models import create_model, create_loss, InferenceWrapper, save_checkpoint, load_model
    from safeland.models.decode import decode
    model = create_model("or-slznet", mode="rgb")            # ImageNet Lite0 RGB encoder
    out = model(image)                                       # {"logits": (B, 4, H, W)}
    loss, logs = create_loss(model.output_kind, preset="aeroscapes", beta=3.0)(out, {"ranks": ranks})
    score, ranks, confidence = decode(model.output_kind, out, model.levels)

Every model has `spec` (what rebuilds it), `output_kind` ("ordinal" | "classes" | "score"; "detections" for the
detector, "trajectory" for the forecaster), `levels` (5) and `input_mode` ("rgb" | "dfi" | "fusion"); a safety
model's `forward(image, dfi=None)` takes float (B, 3, H, W) in [0, 1] with H, W multiples of 32 and normalises
internally. See docs/models.md (the forecaster: docs/forecast.md).

May import: the base modules and `labels` (the detector's classes). Never a chain (`static`, `landing`,
`dynamic`), `training` or `cli`: the chains build on the models, not the other way round.
"""

from __future__ import annotations

import importlib

# name -> the module that defines it; loaded on first use, so that `safeland.models.onnx` (which a cached ONNX
# start reads) imports no torch. `decode` is not here: the submodule of that name would shadow the function.
_API = {
    "load_model": "checkpoint", "model_from_checkpoint": "checkpoint", "read_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint", "InferenceWrapper": "decode", "WEIGHT_PRESETS": "losses",
    "create_loss": "losses", "MODELS": "zoo", "create_model": "zoo",
}
__all__ = sorted(_API)


def __getattr__(name: str):
    if name in _API:
        return getattr(importlib.import_module(f"safeland.models.{_API[name]}"), name)
    raise AttributeError(f"module 'safeland.models' has no attribute {name!r}")
