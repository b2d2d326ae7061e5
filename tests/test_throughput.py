"""Issue 20: the ONNX export cache, the outputs of `safeland map`, the overlapped pipeline and the finer
landing passes that run only where they can change the sites."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from PIL import Image

from safeland.cli import main
from safeland.errors import SafelandError
from tests.tiny import write_tiny_checkpoint


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    return write_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.pt", resize_short_px=64)


# ---------------------------------------------------------------------------------------- export cache
def test_onnx_export_is_cached_checked_and_rebuilt_when_corrupt(tiny_ckpt, tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    from safeland.models import onnx as export
    from safeland.static.predictor import Predictor

    monkeypatch.setenv("SAFELAND_CACHE_DIR", str(tmp_path / "cache"))
    rgb = np.random.default_rng(0).integers(0, 256, (70, 100, 3), dtype=np.uint8)
    exports = []
    real = export.onnx_bytes
    monkeypatch.setattr(export, "onnx_bytes", lambda *a, **k: exports.append(1) or real(*a, **k))
    first = Predictor.load(tiny_ckpt, backend="onnx").predict(rgb)
    entries = sorted((tmp_path / "cache" / "onnx").glob("*.onnx"))
    assert len(exports) == 1 and len(entries) == 1
    again = Predictor.load(tiny_ckpt, backend="onnx")
    assert len(exports) == 1 and again.resize_short_px == 64  # metadata read back from the cached file
    np.testing.assert_array_equal(again.predict(rgb).ranks, first.ranks)
    # another decoding threshold is another entry
    Predictor.load(tiny_ckpt, backend="onnx", rank_threshold=0.75)
    assert len(exports) == 2
    # a damaged entry is not trusted: rebuilt, and the maps are right again
    data = bytearray(entries[0].read_bytes())
    data[len(data) // 2] ^= 0xFF
    entries[0].write_bytes(bytes(data))
    rebuilt = Predictor.load(tiny_ckpt, backend="onnx").predict(rgb)
    assert len(exports) == 3
    np.testing.assert_array_equal(rebuilt.ranks, first.ranks)
    # a truncated entry whose digest file is gone, too
    entries[0].write_bytes(entries[0].read_bytes()[:100])
    entries[0].with_suffix(".json").unlink()
    Predictor.load(tiny_ckpt, backend="onnx")
    assert len(exports) == 4
    # a changed checkpoint is another key
    other = write_tiny_checkpoint(tmp_path / "other.pt", resize_short_px=96)
    assert export.onnx_cache_key(other) != export.onnx_cache_key(tiny_ckpt)


def test_cached_start_imports_neither_torch_nor_onnx(tiny_ckpt, tmp_path):
    pytest.importorskip("onnxruntime")
    env = dict(os.environ, SAFELAND_CACHE_DIR=str(tmp_path / "c"))
    code = ("import sys; from safeland.static.predictor import Predictor; Predictor.load(sys.argv[1], backend='onnx'); "
            "print('torch' in sys.modules, 'onnx' in sys.modules)")
    subprocess.run([sys.executable, "-c", code, str(tiny_ckpt)], env=env, check=True, capture_output=True)
    out = subprocess.run([sys.executable, "-c", code, str(tiny_ckpt)], env=env, check=True, capture_output=True,
                         text=True).stdout.split()
    assert out == ["False", "False"]


def test_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    from safeland.models.onnx import cache_dir

    monkeypatch.delenv("SAFELAND_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "safeland"
    monkeypatch.setenv("SAFELAND_CACHE_DIR", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"


# --------------------------------------------------------------------------------------------- outputs
def _map(h=60, w=90, seed=0):
    from safeland.types import SafetyMap

    rng = np.random.default_rng(seed)
    ranks = rng.integers(0, 5, (h, w)).astype(np.uint8)
    ranks[0, 0] = 255
    return SafetyMap(score=rng.random((h, w), dtype=np.float32), ranks=ranks,
                     confidence=rng.random((h, w), dtype=np.float32), levels=5)


def test_outputs_keep_what_the_docs_say(tmp_path):
    from safeland import viz
    from safeland.static.mapping import check_save, write_map_outputs
    from safeland.types import SafetyMap

    smap, rgb = _map(), np.full((60, 90, 3), 100, np.uint8)
    written = write_map_outputs(tmp_path, "a", rgb, smap, "all", pictures="png")
    assert [p.name for p in written] == ["a_ranks.png", "a_score.png", "a_heat.png", "a_overlay.png", "a.npz"]
    ranks_png = Image.open(tmp_path / "a_ranks.png")
    assert ranks_png.mode == "P"
    np.testing.assert_array_equal(np.asarray(ranks_png), smap.ranks)  # the values are the ranks
    np.testing.assert_array_equal(np.asarray(ranks_png.convert("RGB")), viz.rank_palette(smap.ranks))  # colours
    z = np.load(tmp_path / "a.npz")
    assert z["ranks"].dtype == np.uint8 and z["score"].dtype == np.float16
    np.testing.assert_array_equal(z["ranks"], smap.ranks)
    assert np.abs(z["score"].astype(np.float32) - smap.score).max() <= 2.5e-4
    assert np.abs(z["confidence"].astype(np.float32) - smap.confidence).max() <= 2.5e-4
    overlay = viz.overlay(rgb, viz.rank_palette(smap.ranks), alpha=0.5)  # lossless through the fast encoder
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "a_overlay.png")), overlay)
    gray = np.asarray(Image.open(tmp_path / "a_score.png"))
    assert np.abs(gray / 255.0 - smap.score).max() <= 0.5 / 255 + 1e-6
    # the default pictures are JPEG and the data outputs are unchanged
    jpg = write_map_outputs(tmp_path / "j", "a", rgb, smap, "all")
    assert [p.name for p in jpg] == ["a_ranks.png", "a_score.png", "a_heat.jpg", "a_overlay.jpg", "a.npz"]
    assert Image.open(tmp_path / "j" / "a_overlay.jpg").format == "JPEG"
    for name in ("a_ranks.png", "a_score.png"):
        assert (tmp_path / "j" / name).read_bytes() == (tmp_path / name).read_bytes()
    # on a map with regions (not per-pixel noise) the JPEG overlay is the picture within a few grey levels
    blocky = SafetyMap.from_ranks(np.kron(np.arange(6, dtype=np.uint8).reshape(2, 3) % 5, np.ones((30, 30), np.uint8)))
    write_map_outputs(tmp_path / "b", "a", rgb, blocky, "overlay")
    exact = viz.overlay(rgb, viz.rank_palette(blocky.ranks), alpha=0.5).astype(np.int16)
    assert np.abs(np.asarray(Image.open(tmp_path / "b" / "a_overlay.jpg"), np.int16) - exact).mean() < 2
    with pytest.raises(SafelandError, match="picture format must be one of jpg, png"):
        write_map_outputs(tmp_path / "k", "a", rgb, smap, pictures="gif")
    assert check_save("npz, ranks") == ("ranks", "npz")
    for bad in ("ranks,ranks", "nonsense", ""):
        with pytest.raises(SafelandError, match="save must name each output once"):
            check_save(bad)


# -------------------------------------------------------------------------------------------- pipeline
def test_overlapped_keeps_order_overlaps_and_stops_at_the_first_error():
    from safeland.static.mapping import StageTimes, overlapped

    written, threads = [], set()

    def read(i):
        threads.add(threading.current_thread().name)
        time.sleep(0.01)
        return i * 10

    def write(i, data, result):
        threads.add(threading.current_thread().name)
        time.sleep(0.02 * (i % 2))  # out-of-order finishing writes
        written.append(result)

    times = StageTimes()
    got = list(overlapped(range(8), read, lambda i, d: d + 1, write, times=times))
    assert got == [(i, i * 10 + 1) for i in range(8)]
    assert sorted(written) == [i * 10 + 1 for i in range(8)] and times.n == 8
    assert any(t.startswith("safeland-read") for t in threads) and any(t.startswith("safeland-write") for t in threads)
    assert times.read_s > 0 and times.write_s > 0 and times.wall_s > 0

    def bad_read(i):
        if i == 3:
            raise SafelandError("photo 3 is broken")
        return i

    with pytest.raises(SafelandError, match="photo 3"):
        list(overlapped(range(8), bad_read, lambda i, d: d))
    done = []

    def bad_write(i, d, r):
        if i == 1:
            raise OSError("disk full")
        done.append(i)

    with pytest.raises(OSError, match="disk full"):
        list(overlapped(range(50), lambda i: i, lambda i, d: d, bad_write, writers=1))
    assert len(done) < 50  # stopped early
    gen = overlapped(range(100), lambda i: i, lambda i, d: d, lambda i, d, r: None, prefetch=1)
    assert next(gen) == (0, 0)
    gen.close()  # a consumer that stops early: the threads end, nothing hangs


# ------------------------------------------------------------------------------ finer passes, needed only
def _context_runner(image, dfi=None):
    """A fake network whose output depends on its neighbourhood (a 9x9 box blur of the red channel, reflected
    at the tile border), so tiling and blending matter as they do for a CNN."""
    import cv2

    score = cv2.blur(np.ascontiguousarray(image[0, 0]), (9, 9))
    return score, np.minimum((score * 5).astype(np.int64), 4), np.ones_like(score)


def test_finer_pass_skips_tiles_without_landable_pixels_and_keeps_the_sites():
    from safeland.static.predictor import Predictor
    from safeland.static.merge import merge_cautious
    from safeland.landing import LandingSpec, landable_mask, select_sites

    pred = Predictor(_context_runner, resize_short_px=64, tile_px=64, overlap_px=16)
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (96, 160, 3), dtype=np.uint8)
    rgb[:, :50, 0] = rng.integers(200, 256, (96, 50), dtype=np.uint8)  # a bright (landable) left strip
    rgb[:, 50:, 0] //= 3  # unlandable elsewhere
    spec = LandingSpec(footprint_px=6, mode="threshold", min_rank=4, min_confidence=0.0, top_k=3)
    full = merge_cautious(pred.predict_zooms(rgb, zooms=(1, 2)))
    pred.network_calls = 0
    one, needed_only = pred.predict_with_cautious(rgb, zooms=(1, 2), needed=lambda m: landable_mask(m, spec))
    calls_needed = pred.network_calls
    pred.network_calls = 0
    pred.predict_with_cautious(rgb, zooms=(1, 2))
    calls_all = pred.network_calls
    land = landable_mask(one, spec)
    assert 0.05 < land.mean() < 0.5, "the test image must hold landable and unlandable ground"
    assert calls_needed < calls_all
    for name in ("score", "ranks", "confidence"):  # exact wherever the 1x map is landable
        np.testing.assert_array_equal(getattr(needed_only, name)[land], getattr(full, name)[land])
    np.testing.assert_array_equal(landable_mask(needed_only, spec), landable_mask(full, spec))
    a, b = select_sites(full, spec), select_sites(needed_only, spec)
    assert a.sites and [s.to_dict() for s in a.sites] == [s.to_dict() for s in b.sites]
    # outside the needed pixels the merge is the 1x map
    assert (needed_only.ranks[~land] >= full.ranks[~land]).all()
    # nothing landable: the 1x pass only
    pred.network_calls = 0
    pred.predict_with_cautious(rgb, zooms=(1, 2), needed=lambda m: np.zeros(m.shape, bool))
    one_x = pred.network_calls
    pred.network_calls = 0
    pred.predict(rgb)
    assert one_x == pred.network_calls


# --------------------------------------------------------------------- finer passes, the sites' tiles only
def _sites(sel):
    return [s.to_dict() for s in sel.sites], sel.refusal


def _blob_photo(seed: int, h: int = 96, w: int = 160) -> np.ndarray:
    """Bright (landable) ground with dark blobs of a few photo px (visible at 2x, blurred away at 1x) and a
    few large dark patches."""
    rng = np.random.default_rng(seed)
    rgb = np.full((h, w, 3), 230, np.uint8)
    rgb[..., 0] = rng.integers(215, 256, (h, w), dtype=np.uint8)
    for _ in range(int(rng.integers(3, 12))):  # small obstacles
        y, x, r = int(rng.integers(0, h)), int(rng.integers(0, w)), int(rng.integers(1, 4))
        rgb[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1, 0] = 0
    for _ in range(int(rng.integers(0, 3))):  # large unlandable patches
        y, x = int(rng.integers(0, h - 20)), int(rng.integers(0, w - 30))
        rgb[y:y + int(rng.integers(10, 40)), x:x + int(rng.integers(10, 50)), 0] //= 4
    return rgb


def _small_tile_predictor():
    from safeland.static.predictor import Predictor

    # 1x: 48x80 working image in 6 tiles; 2x: the photo's 96x160 in 28 tiles of 32 px
    return Predictor(_context_runner, resize_short_px=48, tile_px=32, overlap_px=8)


@pytest.mark.parametrize("coarse_px", [256, 32])  # 32: the first guess runs on a 3x smaller map
def test_site_tiles_give_the_sites_of_the_full_cautious_map_on_synthetic_maps(coarse_px, monkeypatch):
    from safeland.static.merge import merge_cautious
    from safeland.landing import LandingSpec, cautious, select_sites, select_sites_cautious

    monkeypatch.setattr(cautious, "COARSE_SHORT_PX", coarse_px)
    pred = _small_tile_predictor()
    specs = [LandingSpec(footprint_px=10, mode="threshold", min_rank=4, min_confidence=0.0, top_k=3),
             LandingSpec(footprint_px=14, mode="threshold", min_rank=3, min_confidence=0.0, top_k=2),
             LandingSpec(footprint_px=8, mode="emergency", min_confidence=0.0, top_k=4),
             LandingSpec(footprint_px=90, mode="threshold", min_rank=4, min_confidence=0.0, top_k=3)]  # refused
    saved = refused = 0
    for seed in range(8):
        rgb = _blob_photo(seed)
        full = merge_cautious(pred.predict_zooms(rgb, zooms=(1, 2)))
        for spec in specs:
            pred.network_calls = 0
            res = select_sites_cautious(pred.cautious_passes(rgb, zooms=(1, 2)), spec)
            want = select_sites(full, spec)
            assert _sites(res.selection) == _sites(want), (seed, spec)
            assert res.tiles_total == 28 and pred.network_calls == 6 + res.tiles_run
            # everywhere the sites read, the map equals the full merge bit for bit; elsewhere it is the 1x map
            for name in ("score", "ranks", "confidence"):
                got, ref, one = (getattr(m, name) for m in (res.map, full, res.first))
                np.testing.assert_array_equal(got[res.exact], ref[res.exact])
                np.testing.assert_array_equal(got[~res.exact], one[~res.exact])
            saved += res.tiles_run < res.tiles_total
            if want.refusal is not None:
                refused += 1
                assert res.selection.landable_fraction == want.landable_fraction
                assert res.selection.largest_safe_radius_px == want.largest_safe_radius_px
    assert saved >= 16 and refused >= 4  # the test holds cheap answers and refusals


@pytest.mark.parametrize("coarse_px", [256, 32])
def test_site_tiles_choose_again_when_the_finer_pass_lowers_the_best_1x_site(coarse_px, monkeypatch):
    from safeland.static.merge import merge_cautious
    from safeland.landing import LandingSpec, cautious, select_sites, select_sites_cautious

    monkeypatch.setattr(cautious, "COARSE_SHORT_PX", coarse_px)
    pred = _small_tile_predictor()
    rgb = np.full((96, 160, 3), 230, np.uint8)
    rgb[46:51, 78:83, 0] = 0  # a 5 px obstacle under the nadir point, where the 1x map lands
    spec = LandingSpec(footprint_px=10, mode="threshold", min_rank=4, min_confidence=0.0, top_k=1)
    one = pred.predict(rgb)
    full = merge_cautious(pred.predict_zooms(rgb, zooms=(1, 2)))
    on_1x, on_full = select_sites(one, spec).best, select_sites(full, spec).best
    assert on_1x is not None and on_full is not None
    assert math.dist(on_1x.center_px, (80, 48)) < 3 < math.dist(on_full.center_px, on_1x.center_px)
    res = select_sites_cautious(pred.cautious_passes(rgb), spec)
    assert _sites(res.selection) == _sites(select_sites(full, spec))
    assert res.tiles_run < res.tiles_total
    if coarse_px == 256:  # no first guess on this small map: the first round chooses on the 1x map alone
        assert res.rounds >= 2
        # stopped after the first round (not proven exact), it would still land on the obstacle
        first = select_sites_cautious(pred.cautious_passes(rgb), spec, max_rounds=1)
        assert first.selection.best.center_px == on_1x.center_px


def test_site_tiles_run_fewer_tiles_than_needed_and_all_on_a_small_landable_area():
    from safeland.static.merge import merge_cautious
    from safeland.landing import LandingSpec, landable_mask, select_sites, select_sites_cautious

    pred = _small_tile_predictor()
    rgb = np.full((96, 160, 3), 230, np.uint8)
    rgb[..., 0] = 40   # unlandable ...
    rgb[20:70, 10:80, 0] = 230  # ... but for a 70 x 50 px field
    spec = LandingSpec(footprint_px=10, mode="threshold", min_rank=4, min_confidence=0.0, top_k=1)
    calls = {}
    for mode in ("all", "needed", "sites"):
        pred.network_calls = 0
        if mode == "sites":
            res = select_sites_cautious(pred.cautious_passes(rgb), spec)
            sel = res.selection
        else:
            _, m = pred.predict_with_cautious(rgb, needed=(lambda x: landable_mask(x, spec)) if mode == "needed"
                                              else None)
            sel = select_sites(m, spec)
        calls[mode] = pred.network_calls
        if mode == "all":
            want = _sites(sel)
        assert sel.sites and _sites(sel) == want, mode
    assert calls["sites"] < calls["needed"] < calls["all"] == 6 + 28
    full = merge_cautious(pred.predict_zooms(rgb, zooms=(1, 2)))
    assert _sites(select_sites(full, spec)) == want


def test_landing_map_predictor_gives_the_sites_of_every_zoom_tiles_mode():
    from safeland.landing import ZOOM_TILES, LandingSpec, landing_map_predictor, select_sites

    pred = _small_tile_predictor()
    rgb = np.full((96, 160, 3), 230, np.uint8)
    rgb[..., 0] = 40
    rgb[20:70, 10:80, 0] = 230
    spec = LandingSpec(footprint_px=10, mode="threshold", min_rank=4, min_confidence=0.0, top_k=1)
    got = {}
    for mode in ZOOM_TILES:
        first, m, sel = landing_map_predictor(pred, (1.0, 2.0), spec, mode)(rgb)
        assert (sel is not None) == (mode == "sites") and first.shape == m.shape == rgb.shape[:2]
        got[mode] = _sites(sel if sel is not None else select_sites(m, spec))
    assert got["sites"] and got["sites"] == got["needed"] == got["all"]
    with pytest.raises(SafelandError, match="zoom_tiles must be one of sites, needed, all"):
        landing_map_predictor(pred, (1.0, 2.0), spec, "some")


def test_site_tiles_keep_pitched_cameras_on_the_landable_tiles():
    from safeland.static.merge import merge_cautious
    from safeland.landing import LandingSpec, select_sites, select_sites_cautious
    from safeland.types import Camera

    pred = _small_tile_predictor()
    rgb = _blob_photo(5)
    cam = Camera.from_fov(160, 96, hfov_deg=60, altitude_m=10, pitch_deg=20)
    spec = LandingSpec(camera=cam, footprint_m=0.6, margin_m=0.1, mode="threshold", min_rank=4,
                       min_confidence=0.0, top_k=2)
    res = select_sites_cautious(pred.cautious_passes(rgb), spec)
    full = merge_cautious(pred.predict_zooms(rgb, zooms=(1, 2)))
    assert res.rounds == 1 and _sites(res.selection) == _sites(select_sites(full, spec))


def _reference_merged(passes):
    """What `CautiousPasses.merged` computed before it was fused: per finer pass, its blended cached tiles at
    the photo's size, taken where `exact` and the 1x map elsewhere, all merged with `merge_cautious`."""
    from safeland.static.merge import merge_cautious
    from safeland.types import SafetyMap

    first, maps = passes.first, [passes.first]
    for p in passes._passes:
        if p["cache"]:
            m = passes.predictor._to_map(*passes.predictor._run_tiled(p["x"], p["d"], p["cache"]), passes.shape)
            maps.append(SafetyMap(score=np.where(passes.exact, m.score, first.score),
                                  ranks=np.where(passes.exact, m.ranks, first.ranks),
                                  confidence=np.where(passes.exact, m.confidence, first.confidence),
                                  levels=m.levels))
    return merge_cautious(maps) if len(maps) > 1 else first


@pytest.mark.parametrize("zooms", [(1, 2), (1, 1.5, 2)])
def test_cautious_merge_equals_the_full_merge_round_by_round(zooms):
    """The fused merge of `CautiousPasses` (one pass per array, in place) is the old where + merge_cautious
    bit for bit after each of several partial rounds, and every exact pixel equals the full cautious map."""
    from safeland.static.merge import merge_cautious

    pred = _small_tile_predictor()
    rgb = _blob_photo(11)
    full = merge_cautious(pred.predict_zooms(rgb, zooms=zooms))
    passes = pred.cautious_passes(rgb, zooms=zooms)
    rng = np.random.default_rng(0)
    rounds = 0
    while not passes.exact.all():
        region = np.zeros(passes.shape, bool)
        y, x = int(rng.integers(0, passes.shape[0])), int(rng.integers(0, passes.shape[1]))
        region[max(0, y - 6):y + 6, max(0, x - 9):x + 9] = True
        if passes.require(region) == 0:
            continue
        rounds += 1
        got, want = passes.merged(), _reference_merged(passes)
        for name in ("score", "ranks", "confidence"):
            a, b = getattr(got, name), getattr(want, name)
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (name, rounds)
            np.testing.assert_array_equal(a[passes.exact], getattr(full, name)[passes.exact])
        assert 0 < passes.exact.mean()
    assert rounds >= 3


def test_fused_merge_keeps_unknown_ranks_and_the_lower_reading():
    """`merge_where` against merge_cautious on random maps with unknown (255) ranks on either side."""
    from safeland.static.merge import merge_where, merge_cautious
    from safeland.types import SafetyMap

    rng = np.random.default_rng(1)

    def rand_map():
        ranks = rng.integers(0, 5, (40, 50)).astype(np.uint8)
        ranks[rng.random((40, 50)) < 0.2] = 255
        return SafetyMap(score=rng.random((40, 50), dtype=np.float32), ranks=ranks,
                         confidence=rng.random((40, 50), dtype=np.float32), levels=5)

    a, b, where = rand_map(), rand_map(), rng.random((40, 50)) < 0.5
    got = merge_where(a, b, where)
    want = merge_cautious([a, SafetyMap(score=np.where(where, b.score, a.score), ranks=np.where(where, b.ranks, a.ranks),
                                        confidence=np.where(where, b.confidence, a.confidence), levels=5)])
    for name in ("score", "ranks", "confidence"):
        assert getattr(got, name).tobytes() == getattr(want, name).tobytes(), name
    assert (got.ranks[where & ((a.ranks == 255) | (b.ranks == 255))] == 255).all()
    assert (got.ranks[~where] == a.ranks[~where]).all()


def test_partial_tile_blend_equals_the_full_blend_where_its_tiles_ran():
    """`_run_tiled` with a cache of some tiles: every working pixel whose covering tiles all ran has the
    full blend's value bit for bit (score, ranks, confidence); with every tile cached, the whole map."""
    pred = _small_tile_predictor()
    x = (_blob_photo(4).astype(np.float32) / 255.0).transpose(2, 0, 1)
    grid = pred._tile_grid(*x.shape[1:])
    full = pred._run_tiled(x, None)
    cache_all = {(yi, xi): pred._run_one(x[:, sl[0], sl[1]], None) for yi, xi, sl in grid}
    for a, b in zip(pred._run_tiled(x, None, cache_all), full):
        assert a.tobytes() == b.tobytes()
    rng = np.random.default_rng(2)
    for _ in range(5):
        keep = {k: v for k, v in cache_all.items() if rng.random() < 0.5}
        missing = np.zeros(x.shape[1:], bool)
        for yi, xi, sl in grid:
            if (yi, xi) not in keep:
                missing[sl] = True
        covered = ~missing
        for a, b in zip(pred._run_tiled(x, None, keep), full):
            np.testing.assert_array_equal(a[covered], b[covered])


def test_rank_colours_and_png_encode_of_views_match_the_plain_numpy_ones(tmp_path):
    """The cv2.LUT rank colours equal the palette gathered by numpy for every value (2-D, 1-D, empty, 3
    levels, int64 input); the fast PNG encoder writes a non-contiguous view's pixels unchanged."""
    from safeland import viz
    from safeland.io import write_png

    for levels in (5, 3):
        lut = np.tile(viz.IGNORE_COLOR, (256, 1))
        lut[:levels] = viz.RANK_COLORS if levels == 5 else viz.RANK_COLORS[[0, 2, 4]]
        img = np.arange(256 * 3, dtype=np.int64).reshape(48, 16) % 256
        for ranks in (img, img[:, ::3], img.ravel(), np.zeros((0, 4), np.uint8)):
            got = viz.rank_palette(ranks, levels=levels)
            assert got.dtype == np.uint8 and got.shape == ranks.shape + (3,)
            np.testing.assert_array_equal(got, lut[ranks.astype(np.uint8)])
    rgb = np.random.default_rng(3).integers(0, 256, (30, 80, 3), dtype=np.uint8)
    view = rgb[::2, 1::3]
    write_png(tmp_path / "v.png", view, compress_level=1)
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "v.png")), view)


def test_map_cli_zoom_tiles_modes_write_the_same_sites(tiny_ckpt, tmp_path):
    import json

    photo = tmp_path / "p.png"
    Image.fromarray(_blob_photo(1, 128, 192)).save(photo)
    docs = {}
    for mode in ("all", "needed", "sites"):
        out = tmp_path / mode
        assert main(["map", str(photo), "--out", str(out), "--model", str(tiny_ckpt), "--backend", "torch",
                     "--no-progress", "--sites", "--footprint-px", "12", "--mode", "threshold", "--min-rank", "0",
                     "--min-confidence", "0",
                     "--zoom-tiles", mode]) == 0
        doc = json.loads((out / "p_sites.json").read_text())
        docs[mode] = doc["sites"], doc["refusal"]
    assert docs["all"][0] and docs["needed"] == docs["all"] == docs["sites"]


# ------------------------------------------------------------------------------------------------ CLI
def test_map_cli_default_outputs_summary_and_save_option(tiny_ckpt, tmp_path, capsys):
    paths = []
    for i in range(3):
        p = tmp_path / f"p{i}.png"
        Image.fromarray(np.random.default_rng(i).integers(0, 256, (70, 110, 3), dtype=np.uint8)).save(p)
        paths.append(str(p))
    out = tmp_path / "out"
    assert main(["map", *paths, "--out", str(out), "--model", str(tiny_ckpt), "--no-progress"]) == 0
    assert sorted(f.name for f in out.iterdir()) == sorted(f"p{i}{s}" for i in range(3)
                                                           for s in ("_ranks.png", "_overlay.jpg", ".npz"))
    assert "photos/s" in capsys.readouterr().out
    assert main(["map", paths[0], "--out", str(tmp_path / "o2"), "--model", str(tiny_ckpt), "--save", "heat,score",
                 "--backend", "torch"]) == 0
    assert sorted(f.name for f in (tmp_path / "o2").iterdir()) == ["p0_heat.jpg", "p0_score.png"]
    assert main(["map", paths[0], "--out", str(tmp_path / "o4"), "--model", str(tiny_ckpt), "--pictures", "png"]) == 0
    assert sorted(f.name for f in (tmp_path / "o4").iterdir()) == ["p0.npz", "p0_overlay.png", "p0_ranks.png"]
    assert main(["map", paths[0], "--out", str(tmp_path / "o3"), "--model", str(tiny_ckpt), "--save", "ranks,pdf"]) == 2
    assert "--save must name each output once" in capsys.readouterr().err and not (tmp_path / "o3").exists()


# ------------------------------------------------------------------------------------------ orthophotos
def test_windows_tile_the_photo_and_each_keeps_its_own_prediction(tmp_path):
    from safeland.static.predictor import Predictor
    from safeland.static.mapping import map_in_windows, window_bounds

    for size, win, ov in ((300, 64, 16), (64, 64, 16), (50, 64, 16), (1000, 333, 100)):
        b = window_bounds(size, win, ov)
        assert b[0][2] == 0 and b[-1][3] == size
        assert all(b[i][3] == b[i + 1][2] for i in range(len(b) - 1))
        assert all(s <= ks < ke <= e for s, e, ks, ke in b)
    pred = Predictor(_context_runner, resize_short_px=32, tile_px=64, overlap_px=16)
    rgb = np.random.default_rng(5).integers(0, 256, (150, 230, 3), dtype=np.uint8)
    written = map_in_windows(pred, rgb, tmp_path, "ortho", "all", window_px=64, overlap_px=16, preview_px=100)
    assert [p.name for p in written] == ["ortho_ranks.png", "ortho_score.png", "ortho_heat.jpg",
                                         "ortho_overlay.jpg", "ortho.npz"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # the memory maps are gone
    z = np.load(tmp_path / "ortho.npz")
    assert z["ranks"].shape == (150, 230) and z["score"].dtype == np.float16
    np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "ortho_ranks.png")), z["ranks"])
    y0, y1, ky0, ky1 = window_bounds(150, 64, 16)[1]
    x0, x1, kx0, kx1 = window_bounds(230, 64, 16)[2]
    alone = pred.predict(np.ascontiguousarray(rgb[y0:y1, x0:x1]))
    np.testing.assert_array_equal(z["ranks"][ky0:ky1, kx0:kx1], alone.ranks[ky0 - y0:ky1 - y0, kx0 - x0:kx1 - x0])
    assert Image.open(tmp_path / "ortho_overlay.jpg").size == (100, 65)  # shrunk to preview_px


def test_map_cli_windows_large_photos_and_refuses_sites_on_them(tiny_ckpt, tmp_path, capsys):
    p = tmp_path / "ortho.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (200, 260, 3), dtype=np.uint8)).save(p)
    assert main(["map", str(p), "--out", str(tmp_path / "o"), "--model", str(tiny_ckpt), "--window-px", "96"]) == 0
    assert "windows of 96 px" in capsys.readouterr().out
    assert np.load(tmp_path / "o" / "ortho.npz")["ranks"].shape == (200, 260)
    assert main(["map", str(p), "--out", str(tmp_path / "o2"), "--model", str(tiny_ckpt), "--window-px", "96",
                 "--sites", "--footprint-px", "8"]) == 2
    assert "--sites needs whole photos" in capsys.readouterr().err and not (tmp_path / "o2").exists()


# ----------------------------------------------------------------------------------------- scale-out
@pytest.mark.slow
def test_two_dask_workers_write_the_same_maps_as_the_plain_run(tiny_ckpt, tmp_path, capsys):
    pytest.importorskip("distributed")
    folder = tmp_path / "photos"
    folder.mkdir()
    for i in range(5):
        Image.fromarray(np.random.default_rng(i).integers(0, 256, (70, 100, 3), dtype=np.uint8)).save(
            folder / f"f{i}.png")
    common = ["--model", str(tiny_ckpt), "--threads", "1", "--save", "all", "--no-progress"]
    assert main(["map", str(folder), "--out", str(tmp_path / "plain"), *common]) == 0
    uris = [f"file://{folder / f'f{i}.png'}" for i in (0, 1, 2)] + [str(folder / "f3.png"), str(folder / "f4.png")]
    assert main(["map", *uris, "--out", str(tmp_path / "dask"), "--cluster", "local:2", *common]) == 0
    assert "on local:2" in capsys.readouterr().out
    plain = sorted(p.name for p in (tmp_path / "plain").iterdir())
    assert plain == sorted(p.name for p in (tmp_path / "dask").iterdir()) and len(plain) == 25
    for name in plain:
        a, b = tmp_path / "plain" / name, tmp_path / "dask" / name
        if name.endswith(".npz"):
            za, zb = np.load(a), np.load(b)
            for k in za.files:
                np.testing.assert_array_equal(za[k], zb[k])
        else:
            np.testing.assert_array_equal(np.asarray(Image.open(a)), np.asarray(Image.open(b)))


def test_cluster_arguments_are_checked_before_any_work(tmp_path):
    pytest.importorskip("distributed")
    from safeland.static.cluster import map_on_dask, source_stem

    assert source_stem("s3://bucket/flight/0001.jpg?x=1") == "0001" and source_stem("a/b/c.png") == "c"
    with pytest.raises(SafelandError, match="share the name"):
        map_on_dask(["a/x.jpg", "s3://b/x.jpg"], tmp_path, address="local:1")
    with pytest.raises(SafelandError, match="local:N needs a positive number"):
        map_on_dask(["a/x.jpg"], tmp_path, address="local:zero")
    photo = tmp_path / "x.png"
    Image.fromarray(np.zeros((40, 40, 3), np.uint8)).save(photo)
    assert main(["map", str(photo), "--out", str(tmp_path / "o"), "--cluster", "local:zero"]) == 2
    assert not (tmp_path / "o").exists()


def test_large_photos_read_like_read_image(tmp_path):
    from safeland.io import read_image
    from safeland.static.mapping import read_large_photo

    rgb = np.random.default_rng(1).integers(0, 256, (40, 60, 3), dtype=np.uint8)
    for name, img in (("a.png", Image.fromarray(rgb)), ("g.png", Image.fromarray(rgb[..., 0])),
                      ("q.jpg", Image.fromarray(rgb)), ("t.png", Image.fromarray(np.dstack([rgb, rgb[..., :1]])))):
        img.save(tmp_path / name)
        np.testing.assert_array_equal(read_large_photo(tmp_path / name), read_image(tmp_path / name))
    (tmp_path / "bad.jpg").write_bytes(b"not a photo")
    with pytest.raises(SafelandError, match="bad.jpg"):
        read_large_photo(tmp_path / "bad.jpg")
