"""Issue 32, physical ranges: absurd camera and landing values are refused in the library, before any work.

A camera 1000 km up, a 179.999 degree lens, 1e300 m per pixel or a 1e308 m margin used to be accepted and gave
sites with a 0-pixel footprint, or `Infinity` in the sites JSON (not JSON). The bands and their reasons are in
docs/reliability.md ("Physical ranges") and docs/landing.md.
"""

import dataclasses
import json
import re

import numpy as np
import pytest
from PIL import Image

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.landing import LandingSpec, select_sites, sites_document
from safeland.types import Camera, SafetyMap
from tiny import write_tiny_checkpoint


# ------------------------------------------------------------------------------------------------- Camera
@pytest.mark.parametrize("make, words", [
    (lambda: Camera.from_fov(640, 480, 84.0, altitude_m=1e6), ("altitude_m", "1000000", "10000")),
    (lambda: Camera.from_fov(640, 480, 84.0, altitude_m=float("inf")), ("altitude_m", "inf")),
    (lambda: Camera.from_fov(640, 480, 179.999, altitude_m=30.0), ("hfov_deg", "179.999", "170")),
    (lambda: Camera.from_gsd(640, 480, 1e300), ("gsd_m", "1e+300", "5")),
    (lambda: Camera.from_gsd(640, 480, 1e-7), ("gsd_m", "1e-07", "0.001")),
    (lambda: Camera.from_gsd(640, 480, 0.05, altitude_m=1e6), ("altitude_m", "10000")),
    (lambda: Camera(640, 480, float("inf"), float("inf"), 320.0, 240.0, 30.0), ("fx_px", "inf")),
    (lambda: Camera(640, 480, 500.0, 500.0, float("nan"), 240.0, 30.0), ("cx_px", "nan")),
    (lambda: Camera(float("nan"), 480, 500.0, 500.0, 320.0, 240.0, 30.0), ("width_px", "nan")),
])
def test_camera_refuses_values_no_drone_camera_has(make, words):
    with pytest.raises(SafelandError) as exc:
        make()
    msg = str(exc.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_camera_accepts_the_edges_of_its_bands():
    assert Camera.from_fov(4000, 3000, 170.0, altitude_m=10_000.0).altitude_m == 10_000.0
    assert Camera.from_gsd(640, 480, 0.001).gsd_m() == pytest.approx(0.001)
    assert Camera.from_gsd(640, 480, 5.0).gsd_m() == pytest.approx(5.0)
    assert Camera.from_fov(640, 480, 84.0).altitude_m is None  # an unknown altitude stays allowed


# ------------------------------------------------------------------------------------------------- LandingSpec
@pytest.mark.parametrize("kwargs, words", [
    (dict(gsd_m=1e300), ("gsd_m", "1e+300", "5")),
    (dict(gsd_m=1e-6), ("gsd_m", "0.001")),
    # 1.5 m disc at 0.6 m per pixel: 2.5 px across, fewer than the 3 px a footprint must cover
    (dict(gsd_m=0.6), ("footprint", "2.5 px", "3 px")),
    (dict(gsd_m=0.02, footprint_m=1e308), ("footprint_m", "100")),
    (dict(gsd_m=0.02, margin_m=1e308), ("margin_m", "1e+308", "100")),
    (dict(gsd_m=0.02, footprint_m=1e-4, margin_m=0.0), ("footprint", "3 px")),
    (dict(footprint_px=2), ("footprint_px", "3")),
    (dict(footprint_px=1e9), ("footprint_px", "16000")),
    (dict(footprint_px=10, top_k=10 ** 6), ("top_k", "100")),
    # a camera 9 km up with a 64 px wide 84 degree lens sees 250 m per pixel
    (dict(camera=Camera.from_fov(64, 48, 84.0, altitude_m=9000.0)), ("m per pixel", "5")),
    # looking almost at the horizon, the image centre is hundreds of metres a pixel away
    (dict(camera=Camera.from_fov(640, 480, 84.0, altitude_m=30.0, pitch_deg=89.99)), ("m per pixel", "pitch_deg")),
    # gsd_m with a camera of unknown altitude puts it at gsd_m x fx_px
    (dict(gsd_m=4.0, footprint_m=20.0, camera=Camera.from_fov(6000, 4000, 60.0)), ("gsd_m", "altitude")),
])
def test_landing_spec_refuses_physically_absurd_values(kwargs, words):
    with pytest.raises(SafelandError) as exc:
        LandingSpec(**kwargs)
    msg = str(exc.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_landing_spec_keeps_plausible_values():
    assert LandingSpec(gsd_m=0.5).radius_m(0.5) == pytest.approx(0.75)  # 1.5 m at 0.5 m/px: 3 px, the least
    assert LandingSpec(footprint_px=3).footprint_px == 3.0
    assert LandingSpec(gsd_m=0.02, footprint_m=100.0, margin_m=100.0).margin_m == 100.0
    assert LandingSpec(footprint_px=10, top_k=100).top_k == 100
    cam = Camera.from_fov(4000, 3000, 84.0, altitude_m=120.0, pitch_deg=60.0)  # 0.12 m/px at the centre
    assert LandingSpec(camera=cam).pitched
    # weights of any scale, even ones whose sum overflows, normalise to finite numbers summing to 1
    w = LandingSpec(footprint_px=10, weights={"clearance": 1e308, "safety": 1e308, "nadir": 0}).preference_weights
    assert w == {"clearance": 0.5, "safety": 0.5, "nadir": 0.0}


def test_landing_spec_offers_the_pixel_rule_for_other_map_scales():
    spec = LandingSpec(gsd_m=0.02)
    spec.check_footprint_px(0.1)  # 15 px: fine
    with pytest.raises(SafelandError, match="3 px"):
        spec.check_footprint_px(1.0)  # a map 50x coarser than the spec's: 1.5 px


# ------------------------------------------------------------------------------------------------- sites JSON
def test_sites_document_refuses_numbers_json_cannot_write():
    smap = SafetyMap.from_ranks(np.full((40, 40), 4, np.uint8))
    sel = select_sites(smap, LandingSpec(footprint_px=10))
    bad = dataclasses.replace(sel, required_radius_m=float("inf"))
    with pytest.raises(SafelandError, match="infinite or NaN"):
        sites_document(bad, smap.shape, None, source="x")
    json.dumps(sites_document(sel, smap.shape, None, source="x"), allow_nan=False)  # a normal one is plain JSON


# ------------------------------------------------------------------------------------------------- VideoSafety
def _video(**kw):
    from safeland.dynamic.video import VideoSafety

    args = dict(gsd_m=0.05, fps=5.0, detector=None, predictor=None, forecaster="current")
    args.update(kw)
    return VideoSafety(**args)


@pytest.mark.parametrize("kwargs, words", [
    (dict(gsd_m=1e300), ("gsd_m", "5")),
    (dict(gsd_m=1e-6), ("gsd_m", "0.001")),
    (dict(fps=1e9), ("fps", "1000")),
    (dict(fps=1e-6), ("fps", "0.1")),
    (dict(landing=dict(margin_m=1e308)), ("margin_m", "100")),
    (dict(landing=dict(footprint_m=0.05, margin_m=0.0)), ("footprint", "3 px")),  # 1 px at 0.05 m/px
    (dict(landing=dict(speed=3)), ("landing", "speed")),
    (dict(landing=dict(gsd_m=0.1)), ("landing", "gsd_m")),
    (dict(radius_m={"person": 1e9}), ("radius_m", "100")),
    (dict(z=float("nan")), ("z",)),
    (dict(falloff_m=1e308), ("falloff_m", "100")),
    (dict(zooms=(1.0, 1e9)), ("zooms",)),
])
def test_video_safety_checks_its_arguments_when_built(kwargs, words):
    with pytest.raises(SafelandError) as exc:
        _video(**kwargs)
    msg = str(exc.value)
    for w in words:
        assert w in msg, (w, msg)


def test_video_safety_keeps_plausible_values():
    vs = _video(gsd_m=0.03, fps=30.0, landing=dict(footprint_m=0.5, margin_m=0.5), radius_m={"person": 0.4})
    assert vs.gsd_m == 0.03 and vs.fps == 30.0


# ------------------------------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    return write_tiny_checkpoint(tmp_path_factory.mktemp("m") / "tiny.pt", resize_short_px=64)


@pytest.fixture()
def photo(tmp_path):
    path = tmp_path / "p.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 96, 3), dtype=np.uint8)).save(path)
    return path


PARAMETERS = r"\b(altitude_m|gsd_m|hfov_deg|pitch_deg|footprint_m|footprint_px|margin_m|top_k)\b"


@pytest.mark.parametrize("options, flag", [
    (["--altitude-m", "1e6", "--fov-deg", "84"], "--altitude-m"),
    (["--altitude-m", "30", "--fov-deg", "179.999"], "--fov-deg"),
    (["--gsd-m", "1e300"], "--gsd-m"),
    (["--gsd-m", "1e300", "--altitude-m", "30"], "--gsd-m"),
    (["--gsd-m", "0.02", "--margin-m", "1e308"], "--margin-m"),
    (["--gsd-m", "0.02", "--footprint-m", "1e308"], "--footprint-m"),
    (["--gsd-m", "0.6"], "--footprint-m"),
    (["--footprint-px", "1"], "--footprint-px"),
    (["--footprint-px", "8", "--top-k", "1000000"], "--top-k"),
    (["--altitude-m", "30", "--fov-deg", "84", "--pitch-deg", "89.99"], "--pitch-deg"),
])
def test_map_sites_refuses_absurd_physics_in_one_line_before_writing(options, flag, photo, tiny_model, tmp_path,
                                                                     capsys):
    out = tmp_path / "out"
    rc = main(["map", str(photo), "--out", str(out), "--model", str(tiny_model), "--sites", "--no-progress",
               *options])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and flag in err, err
    assert not re.search(PARAMETERS, err), err  # the library's parameter names are given as the command's options
    assert not out.exists()


def test_map_sites_still_runs_with_plausible_physics(photo, tiny_model, tmp_path):
    for k, options in enumerate((["--gsd-m", "0.02"], ["--altitude-m", "10", "--fov-deg", "84"])):
        out = tmp_path / f"o{k}"
        assert main(["map", str(photo), "--out", str(out), "--model", str(tiny_model), "--sites", "--no-progress",
                     *options]) == 0
        json.loads((out / "p_sites.json").read_text())  # strict JSON: Python's reader accepts Infinity, check below
        assert "Infinity" not in (out / "p_sites.json").read_text() and "NaN" not in (out / "p_sites.json").read_text()


def test_map_sites_on_a_large_photo_keeps_the_first_guess_within_the_ranges(tiny_model, tmp_path):
    """`--zoom-tiles sites` first guesses the sites on the map shrunk 3x (`landing.cautious._coarse_guess`): a
    7.5 px disc (1.5 m at 0.2 m per pixel) is 2.5 px there, under LandingSpec's 3 px. The guess must keep to the
    ranges (or be skipped), not refuse a plausible run half-way with a message about a scale the user never gave."""
    path = tmp_path / "big.png"
    Image.fromarray(np.full((768, 1024, 3), 120, np.uint8)).save(path)
    out = tmp_path / "o"
    assert main(["map", str(path), "--out", str(out), "--model", str(tiny_model), "--sites", "--no-progress",
                 "--gsd-m", "0.2", "--mode", "threshold", "--min-rank", "0", "--min-confidence", "0"]) == 0
    assert json.loads((out / "big_sites.json").read_text())["sites"]
