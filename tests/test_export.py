"""ONNX export: parity with PyTorch (scores within 1e-4, identical ranks) at several sizes, CLI, errors."""

import numpy as np
import pytest
import torch

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.export import OnnxRunner, check_parity, export_onnx, onnx_bytes
from safeland.inference import Predictor
from safeland.models import create_model, save_checkpoint
from tiny import TINY_OR_SLZNET

pytest.importorskip("onnxruntime")

TINY_OR = TINY_OR_SLZNET


@pytest.mark.parametrize("name,kwargs", [
    ("or-slznet", dict(mode="rgb", **TINY_OR)),
    ("or-slznet", dict(mode="fusion", **TINY_OR)),
    ("seg-slznet", dict(mode="rgb", encoder="lite0", pretrained=False, decoder_channels=(16, 8, 8), head_channels=8)),
    ("slz-regression", dict(encoder="plain", pretrained=False, decoder_channels=(16, 8, 8, 8))),
])
def test_parity_with_pytorch_at_two_sizes(name, kwargs):
    torch.manual_seed(0)
    model = create_model(name, **kwargs).eval()
    data = onnx_bytes(model, metadata={"levels": 5})
    report = check_parity(model, data, hw_list=((96, 128), (160, 64)))
    assert report["max_score_diff"] <= 1e-4
    assert report["rank_mismatch"] == 0
    assert report["ok"]


def test_export_file_and_onnx_predictor_match_torch(tmp_path):
    torch.manual_seed(1)
    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, create_model("or-slznet", mode="rgb", **TINY_OR), config={"data": {"resize_short_px": 64}})
    assert main(["export", "--model", str(ckpt), "--onnx", str(tmp_path / "m.onnx")]) == 0
    runner = OnnxRunner(tmp_path / "m.onnx")
    assert runner.metadata["resize_short_px"] == 64 and runner.metadata["output_kind"] == "ordinal"
    rgb = np.random.default_rng(0).integers(0, 256, (75, 130, 3), dtype=np.uint8)  # odd size: resize + pad
    a = Predictor.load(ckpt).predict(rgb)
    b = Predictor.load(tmp_path / "m.onnx", backend="onnx").predict(rgb)
    c = Predictor.load(ckpt, backend="onnx").predict(rgb)  # checkpoint exported in memory
    for other in (b, c):
        assert np.abs(a.score - other.score).max() <= 1e-4
        np.testing.assert_array_equal(a.ranks, other.ranks)
    # refuses to overwrite without --overwrite
    assert main(["export", "--model", str(ckpt), "--onnx", str(tmp_path / "m.onnx")]) == 2


def test_export_errors(tmp_path, capsys):
    assert main(["export", "--model", str(tmp_path / "nope.pt"), "--onnx", str(tmp_path / "x.onnx")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"garbage")
    with pytest.raises(SafelandError, match="corrupt"):
        OnnxRunner(bad)
    with pytest.raises(SafelandError, match="--backend onnx"):
        Predictor.load(bad)  # an .onnx file with the torch backend
    with pytest.raises(SafelandError):
        export_onnx(tmp_path / "nope.pt", tmp_path / "y.onnx")
