"""Predictor: any image size, tiling/blending, working resolution, backends, bad inputs."""

import sys

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.static.predictor import Predictor, _ramp, _tile_starts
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
    from safeland.static.merge import merge_cautious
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

    from safeland.models.onnx import export_onnx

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


# ---------------------------------------------------------------- refusal on unfamiliar ground (issue 21)

def _position_runner(calls):
    """A fake network that reads the pixel's column instead of the ground: score = column / width. Mirroring
    the photo moves every reading, so the map and its mirror disagree by |2 x / w - 1| (0 at the centre)."""
    def run(image, dfi=None):
        calls.append(image.shape)
        h, w = image.shape[2:]
        score = np.tile(np.linspace(0.0, 1.0, w, dtype=np.float32), (h, 1))
        return score, np.full((h, w), 4, np.int64), np.ones((h, w), np.float32)
    return run


def test_flip_view_agrees_with_a_ground_reading_model_and_refuses_a_position_reading_one():
    from safeland.static.merge import disagreement
    from safeland.landing import LandingSpec, select_sites
    from safeland.types import IGNORE

    rgb = np.random.default_rng(1).integers(0, 256, (64, 128, 3), dtype=np.uint8)
    ground = Predictor(_pointwise_runner([]), resize_short_px=None)
    one = ground.predict(rgb)
    (flip,) = ground.predict_views(rgb, views=("flip",))
    np.testing.assert_allclose(flip.score, one.score, atol=1e-6)  # mirrored back onto the photo
    assert disagreement([one, flip]).max() < 1e-6
    _, checked = ground.predict_checked(rgb, zooms=(1,), views=("flip",), max_disagreement=0.0)
    np.testing.assert_array_equal(checked.ranks, one.ranks)  # nothing refused where the views agree

    calls = []
    position = Predictor(_position_runner(calls), resize_short_px=None)
    plain, checked = position.predict_checked(rgb, zooms=(1,), views=("flip",), max_disagreement=0.25)
    assert len(calls) == 2  # the photo and its mirror
    x = np.arange(128)
    spread = np.abs(2 * x / 127.0 - 1)
    refused = checked.ranks[0] == IGNORE
    np.testing.assert_array_equal(refused, spread > 0.25 + 1e-6)
    assert (plain.ranks == 4).all() and (checked.confidence[0][refused] == 0).all()
    # every rule treats the refused pixels as unsafe: the site sits in the agreeing centre band
    site = select_sites(checked, LandingSpec(footprint_px=20)).best
    assert abs(site.center_px[0] - 63.5) <= 0.25 * 127 / 2 - 10 + 1
    assert select_sites(plain, LandingSpec(footprint_px=20)).best is not None
    # with no views the check changes nothing, and a threshold of 1 refuses nothing
    _, none = position.predict_checked(rgb, zooms=(1,), views=(), max_disagreement=0.0)
    np.testing.assert_array_equal(none.ranks, plain.ranks)
    _, lax = position.predict_checked(rgb, zooms=(1,), views=("flip",), max_disagreement=1.0)
    assert (lax.ranks != IGNORE).all()
    with pytest.raises(SafelandError, match="max_disagreement"):
        position.predict_checked(rgb, max_disagreement=1.5)
    with pytest.raises(SafelandError, match="views"):
        position.predict_views(rgb, views=("mirror",))


def test_ensemble_members_join_the_disagreement_check():
    """Members' 1x maps join the spread and the merge: a member that reads the ground as this model does
    refuses nothing, one that reads it otherwise refuses exactly where the two differ by more than T."""
    from safeland.static.merge import disagreement, merge_cautious
    from safeland.types import IGNORE

    rgb = np.random.default_rng(4).integers(0, 256, (64, 128, 3), dtype=np.uint8)
    ground = Predictor(_pointwise_runner([]), resize_short_px=None)
    twin = Predictor(_pointwise_runner([]), resize_short_px=None)
    calls = []
    position = Predictor(_position_runner(calls), resize_short_px=None)
    plain, agreed = ground.predict_checked(rgb, zooms=(1,), views=(), max_disagreement=0.0, members=(twin,))
    np.testing.assert_array_equal(agreed.ranks, plain.ranks)
    _, checked = ground.predict_checked(rgb, zooms=(1,), views=(), max_disagreement=0.25, members=(position,))
    assert len(calls) == 1  # the member ran once, on the photo itself
    other = position.predict(rgb)
    refused = disagreement([plain, other]) > 0.25
    assert refused.any() and not refused.all()
    np.testing.assert_array_equal(checked.ranks == IGNORE, refused)
    merged = merge_cautious([plain, other])
    np.testing.assert_array_equal(checked.ranks[~refused], merged.ranks[~refused])
    np.testing.assert_allclose(checked.score[~refused], merged.score[~refused])
    with pytest.raises(SafelandError, match="ensemble members"):
        ground.predict_checked(rgb, zooms=(1,), views=(), members=("model.pt",))
    three = Predictor(_pointwise_runner([]), resize_short_px=None, levels=3)
    with pytest.raises(SafelandError, match="5-rank"):
        ground.predict_checked(rgb, zooms=(1,), views=(), members=(three,))


def test_coarser_view_and_ground_scale_change_the_working_resolution():
    calls = []
    pred = Predictor(_pointwise_runner(calls), resize_short_px=64)
    rgb = np.full((128, 192, 3), 100, np.uint8)
    pred.predict_views(rgb, views=(0.5,))
    assert calls[-1][2:] == (32, 64)  # 32 x 96 working image, padded to a multiple of 32
    scaled = pred.for_ground_scale(0.25)
    assert scaled.resize_short_px == 32 and pred.resize_short_px == 64 and scaled.runner is pred.runner
    small = cv2_resize(rgb, 0.25)
    assert scaled.predict(small).shape == small.shape[:2]
    assert calls[-1][2:] == (32, 64)  # the 32 x 48 photo stays at 32 px: same ground per model pixel as 1x
    assert Predictor(_pointwise_runner([]), resize_short_px=None).for_ground_scale(0.5).resize_short_px is None
    with pytest.raises(SafelandError, match="ground-scale"):
        pred.for_ground_scale(0)


def cv2_resize(rgb, f):
    from safeland.landing.benchmark import rescale_photo
    return rescale_photo(rgb, f)


def test_predict_checked_with_zooms_matches_the_cautious_map_where_views_agree(tiny_ckpt):
    """With a lax threshold and no views, predict_checked is predict_with_cautious; `needed` keeps it."""
    from safeland.landing import LandingSpec, landable_mask

    p = Predictor.load(tiny_ckpt)
    rgb = np.random.default_rng(5).integers(0, 256, (70, 90, 3), dtype=np.uint8)
    one, cautious = p.predict_with_cautious(rgb, zooms=(1, 2))
    one_c, checked = p.predict_checked(rgb, zooms=(1, 2), views=(), max_disagreement=1.0)
    np.testing.assert_array_equal(one_c.ranks, one.ranks)
    np.testing.assert_array_equal(checked.ranks, cautious.ranks)
    spec = LandingSpec(footprint_px=10)
    _, full = p.predict_checked(rgb, zooms=(1, 2), max_disagreement=0.1)
    _, fast = p.predict_checked(rgb, zooms=(1, 2), max_disagreement=0.1, needed=lambda m: landable_mask(m, spec))
    np.testing.assert_array_equal(landable_mask(full, spec), landable_mask(fast, spec))


def test_working_image_is_what_the_network_sees():
    """`working_image`: the photo at the working resolution, (3, h, w) in [0, 1], as the runner gets it
    (before padding)."""
    seen = []

    def run(image, dfi=None):
        seen.append(image[0].copy())
        h, w = image.shape[2:]
        return np.zeros((h, w), np.float32), np.zeros((h, w), np.int64), np.ones((h, w), np.float32)
    pred = Predictor(run, resize_short_px=64)
    rgb = np.random.default_rng(7).integers(0, 256, (128, 192, 3), dtype=np.uint8)
    x = pred.working_image(rgb)
    assert x.shape == (3, 64, 96) and x.dtype == np.float32 and 0.0 <= x.min() and x.max() <= 1.0
    pred.predict(rgb)
    np.testing.assert_array_equal(seen[0], x)
    with pytest.raises(SafelandError, match="too small"):
        pred.working_image(rgb[:4, :4])
