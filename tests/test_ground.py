"""safeland.ground: where a photo's ground resolution comes from (given, EXIF/XMP, unknown) and what a model makes
of it."""

import math

import numpy as np
import pytest
from PIL import Image

from safeland.errors import SafelandError
from safeland.ground import (UNKNOWN, GroundResolution, ModelGround, gsd_from_fov, gsd_from_lens, read_photo_ground,
                             resolve_ground)
from safeland.types import check_gsd

DJI_XMP = ('<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">'
           '<rdf:Description rdf:about="DJI Meta Data" xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/" '
           'drone-dji:AbsoluteAltitude="+312.20" drone-dji:RelativeAltitude="{alt}" '
           'drone-dji:GimbalPitchDegree="{pitch}"/></rdf:RDF></x:xmpmeta>')


def _photo(path, size=(5280, 3956), f35=24, focal_mm=None, plane_res=None, alt="+40.20", pitch="-90.00",
           xmp=True):
    """A JPEG laid out as a DJI camera writes it: EXIF lens tags and the drone-dji XMP packet."""
    exif = Image.Exif()
    ifd = exif.get_ifd(0x8769)
    if f35:
        ifd[0xA405] = f35
    if focal_mm:
        ifd[0x920A] = focal_mm
    if plane_res:
        ifd[0xA20E], ifd[0xA210] = plane_res
    kw = {"xmp": DJI_XMP.format(alt=alt, pitch=pitch).encode()} if xmp else {}
    Image.fromarray(np.zeros((size[1] // 8, size[0] // 8, 3), np.uint8)).resize(size).save(path, exif=exif, **kw)
    return path


def test_a_dji_photo_gives_its_ground_resolution(tmp_path):
    # Mavic 3 class camera (24 mm equivalent, 5280 x 3956) at 40.2 m: about 1.1 cm per pixel
    g = read_photo_ground(_photo(tmp_path / "a.jpg"))
    assert g.source == "exif" and g.altitude_m == pytest.approx(40.2) and g.pitch_deg == pytest.approx(0.0)
    assert g.gsd_m == pytest.approx(40.2 * math.hypot(36, 24) / (24 * math.hypot(5280, 3956)), rel=1e-9)
    assert 0.010 < g.gsd_m < 0.012
    assert g.record()["gsd_source"] == "exif" and "24 mm" in g.detail


def test_focal_length_with_the_focal_plane_resolution(tmp_path):
    # 8.8 mm lens, 400 pixels per mm of sensor (2.5 um pixels): 30 m * 0.0025 / 8.8
    g = read_photo_ground(_photo(tmp_path / "b.jpg", size=(800, 600), f35=None, focal_mm=8.8, plane_res=(400, 4),
                                 alt="+30"))
    assert g.gsd_m == pytest.approx(30 * 0.0025 / 8.8)


def test_a_tilted_gimbal_lengthens_the_slant_range(tmp_path):
    nadir = read_photo_ground(_photo(tmp_path / "n.jpg", size=(800, 600)))
    tilted = read_photo_ground(_photo(tmp_path / "t.jpg", size=(800, 600), pitch="-30.0"))  # 60 deg from nadir
    assert tilted.pitch_deg == pytest.approx(60.0) and tilted.gsd_m == pytest.approx(nadir.gsd_m / 0.5)


@pytest.mark.parametrize("case", ["no_xmp", "no_lens", "zero_altitude", "text_altitude", "not_an_image"])
def test_photos_without_usable_metadata_are_unknown(tmp_path, case):
    p = tmp_path / "x.jpg"
    if case == "not_an_image":
        p.write_text("hello")
    else:
        _photo(p, size=(800, 600), xmp=case != "no_xmp", f35=None if case == "no_lens" else 24,
               alt={"zero_altitude": "+0.0", "text_altitude": "high"}.get(case, "+40"))
    assert read_photo_ground(p) == UNKNOWN
    assert UNKNOWN.record() == {"gsd_m": None, "gsd_source": "unknown"}


def test_the_given_figure_comes_first_then_altitude_and_fov_then_the_photo(tmp_path):
    photo = _photo(tmp_path / "a.jpg", size=(800, 600))
    assert resolve_ground(gsd_m=0.05, photo=photo) == GroundResolution(0.05, "given", detail="given")
    by_fov = resolve_ground(altitude_m=40, hfov_deg=90, width_px=800, photo=photo)
    assert by_fov.source == "given" and by_fov.gsd_m == pytest.approx(80 / 800)
    assert resolve_ground(photo=photo).source == "exif"
    assert resolve_ground() == UNKNOWN
    assert gsd_from_fov(30, 512, 60) == pytest.approx(2 * 30 * math.tan(math.radians(30)) / 512)
    with pytest.raises(SafelandError, match="focal_35mm"):
        gsd_from_lens(30, 800, 600)


@pytest.mark.parametrize("bad", [0, -0.1, 1e-5, 6.0, 1e300, float("nan"), float("inf"), "0.05", True])
def test_implausible_ground_resolutions_are_refused(bad):
    with pytest.raises(SafelandError, match=r"gsd_m must be a positive number of metres per pixel in \[0.001, 5\]"):
        check_gsd("gsd_m", bad)


def test_a_model_scales_photos_to_its_working_resolution_and_says_when_it_cannot_resolve():
    m = ModelGround(0.04, (0.03, 0.05), 0.06)
    assert m.scale_for(0.01) == pytest.approx(0.25) and m.scale_for(0.08) == pytest.approx(2.0)
    assert m.resolves(0.06) and m.resolves(None) and not m.resolves(0.061)
    assert m.too_coarse(0.1) == ("ground resolution 0.100 m/px is coarser than the 0.060 m/px this model "
                                 "resolves: fly lower or give a finer image")
    assert ModelGround.from_record(m.record()) == m and ModelGround.from_record(None) is None
    with pytest.raises(SafelandError, match="malformed"):
        ModelGround.from_record({"working_gsd_m": 0.04})
    with pytest.raises(SafelandError, match="finest, coarsest"):
        ModelGround(0.04, (0.05, 0.03), 0.06)


def test_the_label_size_estimate_is_within_ten_percent_on_the_simulator():
    """Cars of a known 4.4 m in the simulator's frames, whose ground resolution is exact: the estimate (4.5 m cars)
    must land within 10 % (benchmarks/ground_resolution.py measures 2-9 % over 10-80 m)."""
    from safeland.labels.sizes import estimate_gsd
    from safeland.sim import simulate_sequence

    sc = simulate_sequence(seed=1, n_frames=2, size_px=(1024, 768), altitude_m=40, hfov_deg=70, n_people=4, n_cars=8)
    est = estimate_gsd([f.class_ids for f in sc.frames], "sim")
    true = sc.frames[0].camera.gsd_m()
    assert est.kind == "car" and est.objects >= 3 and abs(est.gsd_m / true - 1) < 0.10


def test_the_estimate_reads_people_where_there_are_no_cars_and_nothing_where_there_is_neither():
    from safeland.labels.sizes import estimate_gsd, object_lengths_px

    mask = np.zeros((200, 300), np.uint8)
    for x in (50, 120, 200):
        mask[80:100, x:x + 10] = 10  # three 10 px wide, 20 px long people (class 10 of the sim map)
    mask[0:30, 0:30] = 9  # a car cut by the image border: not measured
    est = estimate_gsd([mask], "sim")
    assert est.kind == "person" and est.objects == 3 and est.gsd_m == pytest.approx(0.5 / 10, rel=0.15)
    assert estimate_gsd([np.zeros((50, 50), np.uint8)], "sim").gsd_m is None
    assert object_lengths_px(mask == 9, 10) == []
