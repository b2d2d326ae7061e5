"""Safety models: a registry, losses, output decoding and self-describing checkpoints.

    from safeland.models import create_model, create_loss, decode, InferenceWrapper, save_checkpoint, load_model
    model = create_model("or-slznet", mode="rgb")            # ImageNet Lite0 RGB encoder
    out = model(image)                                       # {"logits": (B, 4, H, W)}
    loss, logs = create_loss(model.output_kind, preset="aeroscapes", beta=3.0)(out, {"ranks": ranks})
    score, ranks, confidence = decode(model.output_kind, out, model.levels)

Every model has `spec` (what rebuilds it), `output_kind` ("ordinal" | "classes" | "score"), `levels` (5) and
`input_mode` ("rgb" | "dfi" | "fusion"); `forward(image, dfi=None)` takes float (B, 3, H, W) in [0, 1] with
H, W multiples of 32 and normalises internally. See docs/models.md.
"""

from __future__ import annotations

from torch import nn

from safeland.registry import create_from
from safeland.models.checkpoint import load_model, read_checkpoint, save_checkpoint
from safeland.models.decode import InferenceWrapper, decode
from safeland.models.losses import WEIGHT_PRESETS, create_loss
from safeland.models.centernet import CenterNetDetector
from safeland.models.or_slznet import ORSLZNet
from safeland.models.seg_slznet import SEGSLZNet
from safeland.models.slz_regression import SLZRegression

MODELS: dict[str, type[nn.Module]] = {
    "slz-regression": SLZRegression,
    "or-slznet": ORSLZNet,
    "seg-slznet": SEGSLZNet,
    "centernet": CenterNetDetector,  # people and vehicles (safeland.detect), not a safety model
}


def create_model(name: str, **kwargs) -> nn.Module:
    """Build a registered model by name with its keyword arguments (see each class).

    Raises:
        SafelandError: unknown name or bad arguments.
    """
    return create_from(MODELS, name, "model", **kwargs)


__all__ = ["MODELS", "create_model", "create_loss", "decode", "InferenceWrapper", "save_checkpoint",
           "load_model", "read_checkpoint", "WEIGHT_PRESETS"]
