"""Models (safety maps, the detector, the trajectory forecaster): a registry, losses, output decoding and
self-describing checkpoints.

    from safeland.models import create_model, create_loss, decode, InferenceWrapper, save_checkpoint, load_model
    model = create_model("or-slznet", mode="rgb")            # ImageNet Lite0 RGB encoder
    out = model(image)                                       # {"logits": (B, 4, H, W)}
    loss, logs = create_loss(model.output_kind, preset="aeroscapes", beta=3.0)(out, {"ranks": ranks})
    score, ranks, confidence = decode(model.output_kind, out, model.levels)

Every model has `spec` (what rebuilds it), `output_kind` ("ordinal" | "classes" | "score"; "detections" for the
detector, "trajectory" for the forecaster), `levels` (5) and `input_mode` ("rgb" | "dfi" | "fusion"); a safety
model's `forward(image, dfi=None)` takes float (B, 3, H, W) in [0, 1] with H, W multiples of 32 and normalises
internally. See docs/models.md (the forecaster: docs/forecast.md).
"""

from __future__ import annotations

from torch import nn

from safeland.registry import create_from
from safeland.models.checkpoint import load_model, model_from_checkpoint, read_checkpoint, save_checkpoint
from safeland.models.decode import InferenceWrapper, decode
from safeland.models.losses import WEIGHT_PRESETS, create_loss
from safeland.models.centernet import CenterNetDetector
from safeland.forecast.seq2seq import ENSEMBLE_NAME, MODEL_NAME, Seq2SeqAttention, Seq2SeqEnsemble
from safeland.models.or_slznet import ORSLZNet
from safeland.models.seg_slznet import SEGSLZNet
from safeland.models.slz_regression import SLZRegression

MODELS: dict[str, type[nn.Module]] = {
    "slz-regression": SLZRegression,
    "or-slznet": ORSLZNet,
    "seg-slznet": SEGSLZNet,
    "centernet": CenterNetDetector,  # people and vehicles (safeland.detect), not a safety model
    # trajectory forecasters (safeland.forecast; task: forecast): one network, or several averaged
    MODEL_NAME: Seq2SeqAttention,
    ENSEMBLE_NAME: Seq2SeqEnsemble.build,
}


def create_model(name: str, **kwargs) -> nn.Module:
    """Build a registered model by name with its keyword arguments (see each class).

    Raises:
        SafelandError: unknown name or bad arguments.
    """
    return create_from(MODELS, name, "model", **kwargs)


__all__ = ["MODELS", "create_model", "create_loss", "decode", "InferenceWrapper", "save_checkpoint",
           "load_model", "model_from_checkpoint", "read_checkpoint", "WEIGHT_PRESETS"]
