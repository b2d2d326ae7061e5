"""The registry of architectures: every model a checkpoint can name (`spec["name"]`) and `create_model`."""

from __future__ import annotations

from torch import nn

from safeland.models.centernet import CenterNetDetector
from safeland.models.or_slznet import ORSLZNet
from safeland.models.seg_slznet import SEGSLZNet
from safeland.models.seq2seq import ENSEMBLE_NAME, MODEL_NAME, Seq2SeqAttention, Seq2SeqEnsemble
from safeland.models.slz_regression import SLZRegression
from safeland.registry import create_from

MODELS: dict[str, type[nn.Module]] = {
    "slz-regression": SLZRegression,
    "or-slznet": ORSLZNet,
    "seg-slznet": SEGSLZNet,
    "centernet": CenterNetDetector,  # people and vehicles (safeland.dynamic.detect), not a safety model
    # trajectory forecasters (safeland.dynamic.forecast; task: forecast): one network, or several averaged
    MODEL_NAME: Seq2SeqAttention,
    ENSEMBLE_NAME: Seq2SeqEnsemble.build,
}


def create_model(name: str, **kwargs) -> nn.Module:
    """Build a registered model by name with its keyword arguments (see each class).

    Raises:
        SafelandError: unknown name or bad arguments.
    """
    return create_from(MODELS, name, "model", **kwargs)
