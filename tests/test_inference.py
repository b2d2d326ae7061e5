"""Predictor: any image size, tiling/blending, working resolution, backends, bad inputs."""

import sys

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.inference import Predictor, _ramp, _tile_starts
from safeland.models import create_model, save_checkpoint
from tiny import TINY_OR_SLZNET, write_tiny_checkpoint

TINY = dict(mode="rgb", **TINY_OR_SLZNET)


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    return write_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.pt", resize_short_px=96)


def _pointwise_runner(calls):
    """A fake network whose maps depend on each pixel alone: score = red channel, rank = floor(5 * score)."""
    def run(image, dfi=None):
        calls.append(image.shape)
        assert image.shape[2] % 32 == 0 and image.shape[3] % 32 == 0
        score = image[0, 0]
        return score, np.minimum((score * 5).astype(np.int64), 4), 1.0 - image[0, 1]
    return run


def test_tiling_reproduces_a_pointwise_model_exactly():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (300, 500, 3), dtype=np.uint8)
    calls = []
    pred = Predictor(_pointwise_runner(calls), resize_short_px=None, tile_px=128, overlap_px=32)
    smap = pred.predict(rgb)
    assert len(calls) > 1  # the image was tiled
    assert all(c[2:] == (128, 128) for c in calls)
    assert smap.shape == (300, 500)
    np.testing.assert_allclose(smap.score, rgb[..., 0] / 255.0, atol=1e-6)
    np.testing.assert_array_equal(smap.ranks, np.minimum((rgb[..., 0] / 255.0 * 5).astype(np.int64), 4))
    np.testing.assert_allclose(smap.confidence, 1 - rgb[..., 1] / 255.0, atol=1e-6)
    assert smap.ranks.dtype == np.uint8 and smap.score.dtype == np.float32


def test_small_image_runs_in_one_padded_pass():
    calls = []
    rgb = np.full((45, 70, 3), 200, np.uint8)
    smap = Predictor(_pointwise_runner(calls), resize_short_px=None).predict(rgb)
    assert calls == [(1, 3, 64, 96)]
    assert smap.shape == (45, 70)
    np.testing.assert_allclose(smap.score, 200 / 255.0, atol=1e-6)


def test_blend_weights_and_tile_positions():
    assert _tile_starts(300, 128, 32) == [0, 96, 172]
    assert _tile_starts(100, 128, 32) == [0]
    w = _ramp(8, 4, at_start=False, at_end=True)
    np.testing.assert_allclose(w, [0.125, 0.375, 0.625, 0.875, 1, 1, 1, 1])


def test_real_model_odd_and_large_sizes(tiny_ckpt):
    pred = Predictor.load(tiny_ckpt)
    assert pred.resize_short_px == 96  # read from the checkpoint config
    for shape in ((300, 500, 3), (1500, 2000, 3)):
        rgb = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
        smap = pred.predict(rgb)
        assert smap.shape == shape[:2]
        assert smap.ranks.max() <= 4 and 0 <= smap.score.min() and smap.score.max() <= 1
        assert smap.confidence.shape == shape[:2]
    # native resolution + tiling on the real network: still full size and deterministic
    native = Predictor.load(tiny_ckpt, resize_short_px=None, tile_px=256, overlap_px=64)
    rgb = np.random.default_rng(2).integers(0, 256, (300, 500, 3), dtype=np.uint8)
    a, b = native.predict(rgb), native.predict(rgb)
    assert a.shape == (300, 500)
    np.testing.assert_array_equal(a.score, b.score)


def test_bad_inputs(tiny_ckpt, tmp_path):
    pred = Predictor.load(tiny_ckpt)
    with pytest.raises(SafelandError, match="uint8"):
        pred.predict(np.zeros((64, 64, 3), np.float32))
    with pytest.raises(SafelandError, match="RGB"):
        pred.predict(np.zeros((64, 64), np.uint8))
    with pytest.raises(SafelandError, match="no such checkpoint"):
        Predictor.load(tmp_path / "missing.pt")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(SafelandError, match="corrupt"):
        Predictor.load(bad)
    with pytest.raises(SafelandError, match="backend"):
        Predictor.load(tiny_ckpt, backend="tensorrt")
    with pytest.raises(SafelandError, match="multiple of 32"):
        Predictor(lambda *a: None, tile_px=100)


def test_onnx_backend_without_onnxruntime(tiny_ckpt, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import now raises ImportError
    with pytest.raises(SafelandError, match=r"safeland\[onnx\]"):
        Predictor.load(tiny_ckpt, backend="onnx")


def test_dfi_model_needs_dfi(tmp_path):
    path = tmp_path / "fusion.pt"
    save_checkpoint(path, create_model("or-slznet", **{**TINY, "mode": "fusion"}))
    pred = Predictor.load(path)
    rgb = np.zeros((64, 96, 3), np.uint8)
    with pytest.raises(SafelandError, match="DFI"):
        pred.predict(rgb)
    smap = pred.predict(rgb, dfi=np.full((64, 96, 3), 0.5, np.float32))
    assert smap.shape == (64, 96)


def test_predict_cautious_resolves_an_object_lost_at_the_working_resolution():
    """A 4x4 px dark object on a 256 px photo: one pass at 32 px (8x down) blurs it to a light pixel and calls
    it safe; the 64 px pass (zoom 2) keeps a dark pixel, so the cautious merge marks it unsafe, and a landing
    disc chosen on the merged map avoids it while one chosen on the single-pass map covers it."""
    from safeland.landing import LandingSpec, select_sites

    calls = []
    runner = _pointwise_runner(calls)

    def dark_is_unsafe(image, dfi=None):
        score, _, _ = runner(image, dfi)
        return score, np.where(score < 0.5, 0, 4).astype(np.int64), np.ones_like(score)
    rgb = np.full((256, 256, 3), 255, np.uint8)
    rgb[128:132, 128:132] = 0  # aligned with the 4x4 cells of the zoom-2 pass
    pred = Predictor(dark_is_unsafe, resize_short_px=32)
    one = pred.predict(rgb)
    both = pred.predict_cautious(rgb)
    assert [c[2:] for c in calls] == [(32, 32), (32, 32), (64, 64)]
    assert one.ranks[128:132, 128:132].min() == 4            # lost at the working resolution
    assert both.ranks[128:132, 128:132].max() == 0           # seen at twice it
    assert (both.ranks <= one.ranks).all() and (both.confidence <= one.confidence).all()
    plain = select_sites(one, LandingSpec(footprint_px=40)).best
    cautious = select_sites(both, LandingSpec(footprint_px=40)).best
    assert np.hypot(plain.center_px[0] - 129.5, plain.center_px[1] - 129.5) < 20  # the disc covers the object
    assert np.hypot(cautious.center_px[0] - 129.5, cautious.center_px[1] - 129.5) > 20
    # A finer pass never exceeds the photo's pixels: zoom 8 of a 128 px photo runs at 128 px, not 256.
    pred.predict_cautious(rgb[:128, :128].copy(), zooms=(8,))
    assert calls[-1][2:] == (128, 128)
    with pytest.raises(SafelandError, match="zooms"):
        pred.predict_cautious(rgb, zooms=())


def test_merge_cautious_takes_the_lowest_reading_per_pixel():
    from safeland.inference import merge_cautious
    from safeland.types import IGNORE, SafetyMap

    a = SafetyMap(score=np.array([[1.0, 0.2]], np.float32), ranks=np.array([[4, 1]], np.uint8),
                  confidence=np.array([[0.9, 0.9]], np.float32))
    b = SafetyMap(score=np.array([[0.7, 0.9]], np.float32), ranks=np.array([[3, IGNORE]], np.uint8),
                  confidence=np.array([[0.4, 1.0]], np.float32))
    m = merge_cautious([a, b])
    assert m.score[0].tolist() == pytest.approx([0.7, 0.2]) and m.ranks.tolist() == [[3, IGNORE]]
    assert m.confidence[0].tolist() == pytest.approx([0.4, 0.9])
    with pytest.raises(SafelandError, match="one size"):
        merge_cautious([a, SafetyMap.from_ranks(np.zeros((2, 2), np.uint8))])


def test_working_resolution_from_the_checkpoint(tmp_path):
    """The trained short side by default; a chosen inference short side (extra) wins, in torch and in ONNX."""
    pytest.importorskip("onnxruntime")
    import torch

    from safeland.export import export_onnx

    torch.manual_seed(0)
    net = create_model("or-slznet", mode="rgb", **TINY_OR_SLZNET)
    trained = save_checkpoint(tmp_path / "a.pt", net, config={"data": {"resize_short_px": 64}})
    chosen = save_checkpoint(tmp_path / "b.pt", net, config={"data": {"resize_short_px": 64}},
                             extra={"inference_short_px": 96})
    assert Predictor.load(trained).resize_short_px == 64
    assert Predictor.load(chosen).resize_short_px == 96
    assert Predictor.load(chosen, backend="onnx").resize_short_px == 96
    export_onnx(chosen, tmp_path / "b.onnx")
    assert Predictor.load(tmp_path / "b.onnx", backend="onnx").resize_short_px == 96
    assert Predictor.load(chosen, resize_short_px=None).resize_short_px is None  # explicit choice wins


def test_predict_with_cautious_equals_predict_and_predict_cautious(tiny_ckpt):
    p = Predictor.load(tiny_ckpt)
    rgb = np.random.default_rng(5).integers(0, 256, (70, 90, 3), dtype=np.uint8)
    for zooms in ((1, 2), (2,)):
        one, cautious = p.predict_with_cautious(rgb, zooms=zooms)
        np.testing.assert_array_equal(one.ranks, p.predict(rgb).ranks)
        np.testing.assert_array_equal(cautious.ranks, p.predict_cautious(rgb, zooms=zooms).ranks)
        np.testing.assert_allclose(cautious.score, p.predict_cautious(rgb, zooms=zooms).score)
