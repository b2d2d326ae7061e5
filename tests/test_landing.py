"""Landing-site selection on hand-made maps with known answers."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.landing import geometry as geo
from safeland.landing import LandingSpec, select_sites
from safeland.landing.selection import clearance_px, disc_mask
from safeland.types import Camera, SafetyMap

SCHEMA = Path(__file__).resolve().parents[1] / "safeland" / "schemas" / "sites-v1.json"


def disc_ranks(shape, center, radius, inside=4, outside=0):
    h, w = shape
    yy, xx = np.mgrid[:h, :w]
    r = np.full(shape, outside, np.uint8)
    r[(xx - center[0]) ** 2 + (yy - center[1]) ** 2 <= radius ** 2] = inside
    return r


def assert_on_landable(selection, landable):
    for s in selection.sites:
        region = disc_mask(landable.shape, s.center_px, s.radius_px)
        assert landable[region].all(), f"site {s.center_px} touches non-landable ground"


# ----------------------------------------------------------------------------------------------- nadir basics

def test_one_safe_disc_gives_its_centre_in_pixels_and_metres():
    ranks = disc_ranks((200, 300), (120, 80), 40)
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(footprint_m=3.0, margin_m=0.0, gsd_m=0.05, top_k=3))
    assert sel.refusal is None and len(sel.sites) == 1  # a second disc of radius 30 px cannot fit beside it
    s = sel.sites[0]
    assert s.center_px == (120.0, 80.0)
    assert s.radius_px == pytest.approx(30.0) and s.radius_m == pytest.approx(1.5)
    # Ground: east = (x - W/2) * gsd, north = -(y - H/2) * gsd (image top = north).
    assert s.center_m == pytest.approx(((120 - 150) * 0.05, -(80 - 100) * 0.05))
    assert s.min_rank == 4 and s.mean_rank == 4.0 and s.confidence is None
    # Nearest pixel outside the disc is (40, 1) px from the centre: distance sqrt(1601); clearance to its edge
    # is that minus half a pixel.
    assert s.clearance_px == pytest.approx(math.sqrt(1601) - 0.5, abs=1e-3)
    assert s.clearance_m == pytest.approx((math.sqrt(1601) - 0.5) * 0.05, abs=1e-4)
    assert any("clearance" in r for r in s.reasons) and any("nadir" in r for r in s.reasons)


def test_camera_altitude_gives_the_ground_scale():
    cam = Camera.from_fov(300, 200, 90.0, altitude_m=15.0)  # f = 150 px -> 0.1 m/px
    ranks = disc_ranks((200, 300), (200, 60), 50)
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(camera=cam, footprint_m=4.0, margin_m=1.0))
    s = sel.best
    assert sel.gsd_m == pytest.approx(0.1)
    assert s.radius_px == pytest.approx(30.0)  # (2 + 1) m / 0.1 m/px
    assert s.center_px == (200.0, 60.0)
    assert s.center_m == pytest.approx((5.0, 4.0))


def test_footprint_too_large_refuses_with_the_numbers():
    ranks = disc_ranks((200, 300), (120, 80), 40)
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(footprint_m=1.0, margin_m=0.5, gsd_m=0.02))
    assert sel.sites == [] and sel.best is None
    # largest disc diameter 2 * (sqrt(1601) - 0.5) px * 0.02 m/px = 1.5805 m; needed 1 + 2 * 0.5 = 2 m.
    assert sel.refusal.startswith("largest safe disc 1.58 m < footprint 2.00 m (aircraft 1 m + 2 x 0.5 m margin)")
    assert sel.largest_safe_radius_m == pytest.approx((math.sqrt(1601) - 0.5) * 0.02, abs=1e-4)
    assert sel.required_radius_m == pytest.approx(1.0)
    sel_px = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(footprint_px=90))
    assert sel_px.refusal.startswith("largest safe disc 79.0 px < footprint 90.0 px")


def test_no_landable_pixel_is_a_refusal_not_an_error():
    sel = select_sites(SafetyMap.from_ranks(np.full((50, 60), 1, np.uint8)), LandingSpec(footprint_px=10))
    assert sel.sites == [] and sel.refusal.startswith("no landable pixel")
    assert "3000" in sel.refusal and sel.landable_fraction == 0.0
    # Unknown (255) ranks are not landable either.
    sel = select_sites(SafetyMap.from_ranks(np.full((50, 60), 255, np.uint8)), LandingSpec(footprint_px=10))
    assert sel.refusal.startswith("no landable pixel")


def test_image_border_counts_as_unsafe():
    sel = select_sites(SafetyMap.from_ranks(np.full((41, 61), 4, np.uint8)), LandingSpec(footprint_px=41))
    # A 41 px disc fits exactly in a 41 px tall map only centred on row 20; clearance = 20.5 to the border.
    assert sel.best.center_px[1] == 20.0
    assert sel.best.clearance_px == pytest.approx(20.5)
    assert select_sites(SafetyMap.from_ranks(np.full((41, 61), 4, np.uint8)), LandingSpec(footprint_px=42)).refusal


def test_nms_gives_distinct_sites_and_prefers_nadir():
    sel = select_sites(SafetyMap.from_ranks(np.full((200, 200), 4, np.uint8)), LandingSpec(footprint_px=40, top_k=5))
    assert len(sel.sites) == 5
    c = np.array([s.center_px for s in sel.sites])
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
    assert d[np.triu_indices(5, 1)].min() >= 40.0  # discs of radius 20 do not overlap
    assert all(a.score >= b.score for a, b in zip(sel.sites, sel.sites[1:]))
    # Uniform safety: clearance saturates once 20 px of spare room exist; nadir pulls the best to the centre.
    assert sel.sites[0].center_px == pytest.approx((100.0, 100.0), abs=1.0)
    # Two separate discs -> both centres, the roomier one first.
    ranks = disc_ranks((120, 300), (60, 60), 45) | disc_ranks((120, 300), (220, 60), 35)
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(footprint_px=50, top_k=3, weights={"nadir": 0.0}))
    assert [s.center_px for s in sel.sites] == [(60.0, 60.0), (220.0, 60.0)]


def test_modes_nominal_emergency_threshold():
    ranks = np.zeros((100, 300), np.uint8)
    ranks[10:90, 10:140] = 2   # a large moderately safe field
    ranks[30:60, 200:230] = 4  # a very safe patch 30 px wide
    m = SafetyMap.from_ranks(ranks)
    nominal = select_sites(m, LandingSpec(footprint_px=40, mode="nominal"))
    # The 30 px square holds pixel centres 14.5 px from its edges at most: a 29 px disc.
    assert nominal.refusal and "largest safe disc 29.0 px < footprint 40.0 px" in nominal.refusal
    emerg = select_sites(m, LandingSpec(footprint_px=40, mode="emergency"))
    assert emerg.best is not None and 10 <= emerg.best.center_px[0] < 140
    assert emerg.best.min_rank == 2 and any("moderately safe" in r for r in emerg.best.reasons)
    thr = select_sites(m, LandingSpec(footprint_px=40, mode="threshold", min_rank=2))
    assert thr.best.center_px == emerg.best.center_px
    assert select_sites(m, LandingSpec(footprint_px=20, mode="threshold", min_rank=4)).best.center_px[0] >= 200


def test_emergency_ranks_fully_safe_sites_first():
    ranks = np.zeros((120, 400), np.uint8)
    ranks[5:115, 5:250] = 2      # roomy moderately safe field, near the image centre
    ranks[40:80, 330:370] = 3    # a tight safe patch, far from the centre
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(footprint_px=30, mode="emergency", top_k=2))
    assert 330 <= sel.sites[0].center_px[0] < 370 and sel.sites[0].min_rank == 3
    assert sel.sites[1].min_rank == 2 and sel.sites[1].center_px[0] < 250
    # Without tiering (threshold) the roomy field wins.
    thr = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(footprint_px=30, mode="threshold", min_rank=2, top_k=1))
    assert thr.best.min_rank == 2


def test_low_confidence_pixels_count_as_unsafe():
    ranks = np.full((100, 200), 4, np.uint8)
    conf = np.full((100, 200), 0.9, np.float32)
    conf[:, :120] = 0.2
    m = SafetyMap.from_ranks(ranks, confidence=conf)
    sel = select_sites(m, LandingSpec(footprint_px=30, top_k=3))
    assert sel.sites and all(s.center_px[0] - 15 >= 120 for s in sel.sites)
    assert sel.best.confidence == pytest.approx(0.9)
    assert "confidence >= 0.5" in select_sites(m, LandingSpec(footprint_px=90)).refusal
    loose = select_sites(m, LandingSpec(footprint_px=30, min_confidence=0.1))
    assert loose.best.center_px == pytest.approx((100.0, 50.0), abs=1.0)


def test_score_only_and_three_level_maps():
    score = np.zeros((80, 80), np.float32)
    score[10:70, 10:70] = 0.8  # round(4 * 0.8) = 3 = safe
    sel = select_sites(SafetyMap(score=score), LandingSpec(footprint_px=20))
    assert sel.best.min_rank == 3 and sel.best.center_px == pytest.approx((39.5, 39.5), abs=0.5)
    grades = np.zeros((80, 80), np.uint8)
    grades[10:70, 10:70] = 1  # moderate on 3 levels = rank 2: only emergency lands
    m3 = SafetyMap.from_ranks(grades, levels=3)
    assert select_sites(m3, LandingSpec(footprint_px=20)).refusal
    assert select_sites(m3, LandingSpec(footprint_px=20, mode="emergency")).best.min_rank == 2


def test_never_a_site_on_unsafe_ground_random_maps():
    rng = np.random.default_rng(0)
    import cv2
    for i in range(12):
        noise = cv2.GaussianBlur(rng.random((90, 130)).astype(np.float32), (0, 0), 6)
        ranks = np.digitize(noise, np.quantile(noise, [0.2, 0.4, 0.55, 0.75])).astype(np.uint8)
        conf = rng.random((90, 130)).astype(np.float32) * 0.4 + 0.4
        m = SafetyMap.from_ranks(ranks, confidence=conf)
        for mode in ("nominal", "emergency"):
            sel = select_sites(m, LandingSpec(footprint_px=6 + i, mode=mode, top_k=4))
            floor = 3 if mode == "nominal" else 2
            assert_on_landable(sel, (ranks >= floor) & (conf >= 0.5))
            assert (sel.refusal is None) == bool(sel.sites)


def test_clearance_matches_scipy_edt():
    from scipy import ndimage
    rng = np.random.default_rng(1)
    mask = rng.random((40, 50)) > 0.1
    ref = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1] - 0.5
    got = clearance_px(mask)
    assert np.allclose(got[mask], ref[mask], atol=1e-3)
    assert (got[~mask] < 0).all()


# ----------------------------------------------------------------------------------------------- pitched camera

def _axes_by_hand(f, h, pitch_deg, north_m, r):
    """Image semi-axes of a ground disc centred on the camera's forward line (east = 0).

    y: the near / far edge points (north_m -+ r) lie on the symmetry axis; their image rows are
    f * tan(atan(N / h) - pitch). x: x = f E / z with depth z = N sin(t) + h cos(t); maximising
    r cos(p) / (D + r sin(t) sin(p)) over the circle gives f r / sqrt(D^2 - r^2 sin^2 t), D = centre depth.
    """
    t = math.radians(pitch_deg)
    y_far = f * math.tan(math.atan((north_m + r) / h) - t)
    y_near = f * math.tan(math.atan((north_m - r) / h) - t)
    semi_y = (y_far - y_near) / 2.0
    d = north_m * math.sin(t) + h * math.cos(t)
    semi_x = f * r / math.sqrt(d * d - (r * math.sin(t)) ** 2)
    return semi_x, semi_y


def test_projected_ellipse_axes_by_hand():
    cam = Camera.from_fov(640, 480, 90.0, altitude_m=10.0, pitch_deg=45.0)  # f = 320 px
    center, (a, b, ang) = geo.projected_ellipse(geo.img_from_ground(cam), (0.0, 10.0), 1.0)
    sx, sy = _axes_by_hand(320.0, 10.0, 45.0, 10.0, 1.0)
    assert (a, b) == pytest.approx((sx, sy), rel=1e-9)
    assert ang == pytest.approx(0.0, abs=1e-9)
    # The disc centre (on the optical axis) images at the principal point; the ellipse centre lies below it
    # (the near half of the disc looks bigger).
    assert geo.ground_to_image(cam, [[0.0, 10.0]])[0] == pytest.approx((320.0, 240.0))
    assert center[0] == pytest.approx(320.0) and center[1] > 240.0
    # Round trip image <-> ground.
    pts = np.array([[10.0, 470.0], [600.0, 300.0], [320.0, 240.0]])
    assert geo.ground_to_image(cam, geo.image_to_ground(cam, pts)) == pytest.approx(pts)


def test_pitched_camera_site_is_the_right_ellipse():
    cam = Camera.from_fov(640, 480, 90.0, altitude_m=10.0, pitch_deg=45.0)
    # Landable ground = a ground disc of radius 1.3 m around (0, 10) m, drawn in the image.
    poly = geo.ground_to_image(cam, geo.circle_points((0.0, 10.0), 1.3, 360))
    import cv2
    ranks = np.zeros((480, 640), np.uint8)
    cv2.fillPoly(ranks, [np.round(poly).astype(np.int32)], 4)
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(camera=cam, footprint_m=2.0, margin_m=0.0))
    assert sel.rectified and sel.best is not None
    s = sel.best
    assert s.center_m == pytest.approx((0.0, 10.0), abs=0.05)
    sx, sy = _axes_by_hand(320.0, 10.0, 45.0, s.center_m[1], 1.0)
    assert s.ellipse_px[0] == pytest.approx(sx, rel=0.02) and s.ellipse_px[1] == pytest.approx(sy, rel=0.02)
    assert abs(s.ellipse_px[2]) < 2.0
    assert s.ellipse_px[0] > 1.3 * s.ellipse_px[1]  # foreshortened along the pitch direction
    assert s.center_px == pytest.approx((320.0, 240.0), abs=2.0)
    assert s.radius_m == 1.0 and s.clearance_m >= 1.0
    # A footprint that does not fit is refused in metres.
    big = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(camera=cam, footprint_m=3.0, margin_m=0.0))
    assert big.refusal and big.refusal.startswith("largest safe disc") and "< footprint 3.00 m" in big.refusal


def test_pitched_camera_never_covers_a_thin_unsafe_line():
    cam = Camera.from_fov(320, 240, 70.0, altitude_m=8.0, pitch_deg=35.0)
    ranks = np.full((240, 320), 4, np.uint8)
    ranks[:, 160] = 0   # a 1 px pole line down the middle of the image
    ranks[200, :] = 0   # and a wire across the near field
    sel = select_sites(SafetyMap.from_ranks(ranks), LandingSpec(camera=cam, footprint_m=0.8, top_k=4, margin_m=0.0))
    assert sel.sites
    import cv2
    for s in sel.sites:
        poly = geo.ground_to_image(cam, geo.circle_points(s.center_m, s.radius_m, 144))
        region = np.zeros(ranks.shape, np.uint8)
        cv2.fillPoly(region, [np.round(poly * 16).astype(np.int32)], 1, shift=4)
        assert (ranks[region.astype(bool)] >= 3).all()


# ----------------------------------------------------------------------------------------------- bad inputs

@pytest.mark.parametrize("kwargs, match", [
    (dict(footprint_px=-3), "footprint_px"),
    (dict(footprint_m=-1.0, gsd_m=0.1), "footprint_m"),
    (dict(footprint_m=float("nan"), gsd_m=0.1), "footprint_m"),
    (dict(footprint_m=1.0, gsd_m=0.0), "gsd_m"),
    (dict(footprint_m=1.0), "ground scale"),
    (dict(footprint_m=1.0, footprint_px=10, gsd_m=0.1), "exactly one"),
    (dict(), "needs a ground scale.*or footprint_px"),
    (dict(footprint_px=10, margin_m=0.5), "margin_m"),
    (dict(footprint_px=10, margin_m=-0.5, gsd_m=0.1), "margin_m"),
    (dict(footprint_px=10, mode="yolo"), "mode must be one of"),
    (dict(footprint_px=10, mode="threshold"), "min_rank"),
    (dict(footprint_px=10, mode="threshold", min_rank=7), "min_rank"),
    (dict(footprint_px=10, min_rank=2), "min_rank"),
    (dict(footprint_px=10, top_k=0), "top_k"),
    (dict(footprint_px=10, min_confidence=1.5), "min_confidence"),
    (dict(footprint_px=10, weights={"speed": 1}), "weight"),
    (dict(footprint_px=10, weights={"clearance": 0, "safety": 0, "nadir": 0}), "sum to 0"),
    (dict(gsd_m=0.1, camera=Camera.from_fov(40, 40, 60.0, altitude_m=5.0)), "not both"),
    (dict(camera="nadir"), "Camera"),
])
def test_bad_arguments_raise_clear_errors(kwargs, match):
    with pytest.raises(SafelandError, match=match):
        LandingSpec(**kwargs)  # the spec checks itself once, before any map is seen


def test_bad_maps_and_cameras():
    with pytest.raises(SafelandError, match="altitude"):
        Camera.from_fov(100, 100, 60.0, altitude_m=0.0)
    with pytest.raises(SafelandError, match="NaN"):
        SafetyMap(score=np.full((10, 10), np.nan, np.float32))
    m = SafetyMap.from_ranks(np.full((40, 40), 4, np.uint8))
    m.score[3, 3] = np.nan  # corrupted after construction
    with pytest.raises(SafelandError, match="NaN"):
        select_sites(m, LandingSpec(footprint_px=5))
    c = SafetyMap.from_ranks(np.full((40, 40), 4, np.uint8), confidence=np.full((40, 40), np.nan, np.float32))
    with pytest.raises(SafelandError, match="confidence"):
        select_sites(c, LandingSpec(footprint_px=5))
    with pytest.raises(SafelandError, match="SafetyMap"):
        select_sites(np.ones((10, 10)), LandingSpec(footprint_px=5))
    pitched_no_alt = Camera.from_fov(40, 40, 60.0, pitch_deg=20.0)
    with pytest.raises(SafelandError, match="altitude"):
        LandingSpec(camera=pitched_no_alt, footprint_m=1)
    pitched = Camera.from_fov(40, 40, 60.0, altitude_m=5.0, pitch_deg=20.0)
    with pytest.raises(SafelandError, match="ambiguous"):
        LandingSpec(camera=pitched, footprint_px=5, margin_m=0.0)


# ----------------------------------------------------------------------------------------------- outputs

def _site_args(argv):
    from safeland.cli.sites import add_site_arguments
    p = argparse.ArgumentParser()
    add_site_arguments(p)
    return p.parse_args(argv)


def _validate(doc):
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))


def test_sites_json_follows_the_schema_and_overlay_is_written(tmp_path):
    from safeland.cli.sites import handle_sites
    from safeland.io import read_image

    ranks = disc_ranks((120, 160), (60, 60), 45)
    conf = np.full((120, 160), 0.8, np.float32)
    m = SafetyMap.from_ranks(ranks, confidence=conf)
    rgb = np.full((120, 160, 3), 90, np.uint8)
    args = _site_args(["--sites", "--gsd-m", "0.05", "--footprint-m", "2.0", "--margin-m", "0.5", "--top-k", "2"])
    handle_sites(args, rgb, m, tmp_path, "frame1")
    doc = json.loads((tmp_path / "frame1_sites.json").read_text())
    _validate(doc)
    assert doc["schema"] == "safeland.sites" and doc["version"] == 1
    assert doc["refusal"] is None and doc["sites"][0]["center_px"] == [60.0, 60.0]
    assert doc["sites"][0]["radius_px"] == pytest.approx(30.0) and doc["sites"][0]["confidence"] == 0.8
    png = read_image(tmp_path / "frame1_sites.png")
    assert png.shape == (120, 160, 3)
    assert (png[60, 40:81] == 255).all(axis=1).any()  # the white outline of site #1 crosses row 60
    # A refusal is a valid document too, and is written on the picture.
    args = _site_args(["--sites", "--footprint-px", "150"])
    handle_sites(args, rgb, m, tmp_path, "frame2")
    doc2 = json.loads((tmp_path / "frame2_sites.json").read_text())
    _validate(doc2)
    assert doc2["sites"] == [] and doc2["refusal"].startswith("largest safe disc")
    # The schema rejects a document that claims a site and a refusal at once.
    bad = dict(doc2, sites=doc["sites"])
    jsonschema = pytest.importorskip("jsonschema")
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, json.loads(SCHEMA.read_text()))


def test_sites_cli_camera_options(tmp_path):
    from safeland.cli.sites import camera_from_args, handle_sites

    cam = camera_from_args(_site_args(["--altitude-m", "20", "--fov-deg", "90", "--pitch-deg", "30"]), 200, 100)
    assert cam.fx_px == pytest.approx(100.0) and cam.pitch_deg == 30.0 and cam.altitude_m == 20.0
    assert camera_from_args(_site_args([]), 200, 100) is None
    for argv, match in ([["--gsd-m", "0.1", "--fov-deg", "60"], "not both"],
                        [["--gsd-m", "0.1", "--pitch-deg", "20"], "nadir"],
                        [["--altitude-m", "10"], "fov-deg"]):
        with pytest.raises(SafelandError, match=match):
            camera_from_args(_site_args(argv), 200, 100)
    m = SafetyMap.from_ranks(np.full((100, 200), 4, np.uint8))
    with pytest.raises(SafelandError, match="footprint"):
        handle_sites(_site_args(["--sites"]), np.zeros((100, 200, 3), np.uint8), m, tmp_path, "x")
    # Pitched camera through the CLI: the library's default 0.5 m aircraft + 0.5 m margin, ellipse in the JSON.
    handle_sites(_site_args(["--sites", "--altitude-m", "20", "--fov-deg", "90", "--pitch-deg", "30"]),
                 np.zeros((100, 200, 3), np.uint8), m, tmp_path, "p")
    doc = json.loads((tmp_path / "p_sites.json").read_text())
    _validate(doc)
    assert doc["rectified"] is True and doc["required_radius_m"] == 0.75 and len(doc["sites"]) == 3
    # Nothing is written without --sites.
    handle_sites(_site_args([]), np.zeros((100, 200, 3), np.uint8), m, tmp_path, "none")
    assert not (tmp_path / "none_sites.json").exists()


# ----------------------------------------------------------------------------------------------- the spec

def test_one_footprint_meaning_and_default():
    """footprint_m is the aircraft, margin_m is added on every side; one default for every caller."""
    from safeland.landing import DEFAULT_FOOTPRINT_M, DEFAULT_MARGIN_M

    spec = LandingSpec(gsd_m=0.02)
    assert (spec.footprint_m, spec.margin_m) == (DEFAULT_FOOTPRINT_M, DEFAULT_MARGIN_M) == (0.5, 0.5)
    assert spec.radius_m(0.02) == pytest.approx(0.75)
    sel = select_sites(SafetyMap.from_ranks(np.full((200, 200), 4, np.uint8)), spec)
    assert sel.required_radius_px == pytest.approx(37.5) and sel.required_radius_m == pytest.approx(0.75)
    assert LandingSpec(gsd_m=0.1, footprint_m=2.0, margin_m=0.25).radius_m(0.1) == pytest.approx(1.25)
    # A pixel footprint without a scale takes no metric margin; with a scale the margin is added on top.
    assert LandingSpec(footprint_px=40).margin_m == 0.0
    assert LandingSpec(footprint_px=40, gsd_m=0.1).radius_m(0.1) == pytest.approx(2.0 + 0.5)
    # The CLI's --sites and the demo use the same default (no footprint option given).
    args = _site_args(["--sites", "--gsd-m", "0.02"])
    from safeland.cli.sites import spec_from_args
    assert spec_from_args(args, None) == spec
    from safeland import demo
    assert (demo.FOOTPRINT_M, demo.MARGIN_M) == (DEFAULT_FOOTPRINT_M, DEFAULT_MARGIN_M)


def test_spec_is_frozen_and_replace_checks_again():
    from dataclasses import FrozenInstanceError, replace

    spec = LandingSpec(footprint_px=20, weights={"clearance": 2, "safety": 2, "nadir": 0})
    assert spec.preference_weights == {"clearance": 0.5, "safety": 0.5, "nadir": 0.0}
    assert replace(spec, top_k=1).preference_weights == spec.preference_weights
    with pytest.raises(FrozenInstanceError):
        spec.top_k = 5
    with pytest.raises(SafelandError, match="top_k"):
        replace(spec, top_k=0)
    with pytest.raises(SafelandError, match="LandingSpec"):
        select_sites(SafetyMap.from_ranks(np.full((20, 20), 4, np.uint8)), {"footprint_px": 5})
