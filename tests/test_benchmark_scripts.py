"""Helpers inside benchmark scripts that figures in the docs depend on."""

import importlib
import importlib.util
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_val_static_decoding_thresholds():
    """Threshold 0.5 reproduces the shipped decoder; higher thresholds only lower ranks; it restores the decoder."""
    val_static = _load("val_static")
    dec = importlib.import_module("safeland.models.decode")
    original = dec.decode
    logits = {"logits": torch.randn(2, 4, 16, 16, generator=torch.Generator().manual_seed(0)) * 3}
    want = original("ordinal", logits, 5)[1]
    with val_static.decoding_thresholds([0.5] * 4):
        assert torch.equal(dec.decode("ordinal", logits, 5)[1], want)
    with val_static.decoding_thresholds(val_static.parse_thresholds("0.75")):
        cautious = dec.decode("ordinal", logits, 5)[1]
    assert (cautious <= want).all() and (cautious < want).any()
    assert dec.decode is original


def test_val_static_flip_tta_averages_the_mirrored_outputs():
    """The mean of the model's outputs for the image and its mirror image; mirroring the input mirrors it."""
    val_static = _load("val_static")
    from safeland.models import create_model

    model = create_model("or-slznet", mode="rgb", rgb_encoder="plain", pretrained=False).eval()
    tta = val_static.flip_tta(model)
    assert (tta.output_kind, tta.levels, tta.input_mode) == (model.output_kind, model.levels, model.input_mode)
    x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = tta(x)["logits"]
        torch.testing.assert_close(out, torch.flip(tta(torch.flip(x, [-1]))["logits"], [-1]))
        want = 0.5 * (model(x)["logits"] + torch.flip(model(torch.flip(x, [-1]))["logits"], [-1]))
        torch.testing.assert_close(out, want)
        assert not torch.allclose(out, model(x)["logits"])  # strided convolutions are not mirror-symmetric
