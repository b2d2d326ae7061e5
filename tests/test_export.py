"""ONNX export: parity with PyTorch (scores within 1e-4, identical ranks) at several sizes, CLI, errors."""

import numpy as np
import pytest
import torch

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.models.onnx import OnnxRunner, check_parity, export_onnx, onnx_bytes
from safeland.static.predictor import Predictor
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
    with pytest.raises(SafelandError, match="runs only with backend 'onnx'"):
        Predictor.load(bad)  # an .onnx file with the torch backend
    with pytest.raises(SafelandError):
        export_onnx(tmp_path / "nope.pt", tmp_path / "y.onnx")


def test_rank_threshold_in_decoder_torch_onnx_and_file(tmp_path, capsys):
    """Cost-sensitive decoding: 0.5 is the standard rule, higher only lowers ranks; the torch and ONNX backends
    agree; an export bakes the threshold in and refuses to be run with another one."""
    from safeland.models.decode import decode
    from safeland.models.decode import check_rank_threshold

    logits = {"logits": torch.randn(1, 4, 32, 32, generator=torch.Generator().manual_seed(0)) * 3}
    standard = decode("ordinal", logits, 5)[1]
    assert torch.equal(decode("ordinal", logits, 5, 0.5)[1], standard)
    cautious = decode("ordinal", logits, 5, 0.75)[1]
    assert (cautious <= standard).all() and (cautious < standard).any()
    with pytest.raises(SafelandError, match="probability in"):
        check_rank_threshold(1.5)
    with pytest.raises(SafelandError, match="ordinal models"):
        check_rank_threshold(0.75, "classes")

    torch.manual_seed(1)
    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, create_model("or-slznet", mode="rgb", **TINY_OR), config={"data": {"resize_short_px": 64}})
    rgb = np.random.default_rng(0).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    base = Predictor.load(ckpt).predict(rgb).ranks
    t_torch = Predictor.load(ckpt, rank_threshold=0.75)
    assert t_torch.rank_threshold == 0.75
    r_torch = t_torch.predict(rgb).ranks
    assert (r_torch <= base).all()
    np.testing.assert_array_equal(Predictor.load(ckpt, backend="onnx", rank_threshold=0.75).predict(rgb).ranks, r_torch)
    out = tmp_path / "c.onnx"
    assert main(["export", "--model", str(ckpt), "--onnx", str(out), "--rank-threshold", "0.75"]) == 0
    from_file = Predictor.load(out, backend="onnx")
    assert from_file.rank_threshold == 0.75
    np.testing.assert_array_equal(from_file.predict(rgb).ranks, r_torch)
    with pytest.raises(SafelandError, match="export it again with rank_threshold 0.5"):
        Predictor.load(out, backend="onnx", rank_threshold=0.5)
    from PIL import Image

    Image.fromarray(rgb).save(tmp_path / "x.png")
    capsys.readouterr()
    assert main(["map", "--model", str(ckpt), str(tmp_path / "x.png"), "--out", str(tmp_path / "o"),
                 "--rank-threshold", "2"]) == 2
    assert "--rank-threshold: must be a probability" in capsys.readouterr().err and not (tmp_path / "o").exists()
