"""Geometric cues: hand-computed planes and steps, invalid depth, pitched cameras, Mid-Air real data, CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from safeland.static import cues
from safeland.cli import main
from safeland.errors import SafelandError
from safeland.types import Camera

H = W = 96
HFOV = 60.0


def plane_depth(normal_cam, point_cam, K, shape=(H, W)) -> np.ndarray:
    """z-depth of the plane n . X = n . p0 seen through pixels (integer centres) of intrinsics K."""
    h, w = shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    ray = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    n = np.asarray(normal_cam, np.float64)
    return (n @ np.asarray(point_cam, np.float64) / (ray @ n)).astype(np.float32)


def ground_depth_for(camera: Camera) -> np.ndarray:
    """z-depth of flat ground Z = 0 for a (possibly pitched) camera at camera.altitude_m."""
    R = camera.rotation_world_from_camera()
    n_cam = R.T @ np.array([0.0, 0.0, 1.0])  # ground normal (up) in camera coordinates
    p_cam = R.T @ np.array([0.0, 0.0, -camera.altitude_m])  # ground point below the camera
    return plane_depth(n_cam, p_cam, camera.K, (camera.height_px, camera.width_px))


K = cues.intrinsics((H, W), hfov_deg=HFOV)


def test_intrinsics_from_fov_and_default():
    f = (W / 2) / math.tan(math.radians(30))
    assert np.allclose(K, [[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]])
    assert np.allclose(cues.intrinsics((H, W)), K)  # default is 60 degrees
    with pytest.raises(SafelandError, match="fov"):
        cues.intrinsics((H, W), hfov_deg=190)
    with pytest.raises(SafelandError, match="3x3"):
        cues.intrinsics((H, W), K=np.eye(2))


def test_flat_plane_nadir_is_horizontal_and_flat():
    depth = np.full((H, W), 30.0, np.float32)
    n = cues.normals_from_depth(depth, hfov_deg=HFOV)
    assert np.allclose(n, [0.0, 0.0, -1.0], atol=1e-6)
    incl = cues.inclination(n)
    assert incl.max() < 1e-6
    assert cues.flatness(depth).min() == pytest.approx(1.0)
    stack = cues.dfi(depth, hfov_deg=HFOV)
    assert stack.shape == (H, W, 3) and stack.dtype == np.float32
    assert np.allclose(stack[..., 1], 1.0) and np.allclose(stack[..., 2], 0.0, atol=1e-6)


@pytest.mark.parametrize("tilt_deg", [30.0, 10.0, 45.0])
def test_tilted_plane_inclination_is_one_minus_cos(tilt_deg):
    a = math.radians(tilt_deg)
    normal = np.array([0.0, -math.sin(a), -math.cos(a)])  # faces the camera, tilted about the x axis
    depth = plane_depth(normal, [0, 0, 30.0], K)
    n = cues.normals_from_depth(depth, K=K, ksize=5)
    assert np.abs(n - normal).max() < 1e-3  # everywhere, borders included
    incl = cues.inclination(n)
    assert np.abs(incl - (1.0 - math.cos(a))).max() < 1e-3
    # 30 degrees by hand: 1 - cos 30 = 0.1339746
    if tilt_deg == 30.0:
        assert float(np.median(incl)) == pytest.approx(0.1339746, abs=2e-4)


def test_vertical_and_facing_away_normals_clamp():
    n = np.zeros((2, 2, 3), np.float32)
    n[0, 0] = (1, 0, 0)  # vertical wall
    n[0, 1] = (0, 0, 1)  # facing away from the zenith (down-facing)
    n[1, 0] = np.nan
    n[1, 1] = (0, 0, -1)
    incl = cues.inclination(n)
    assert incl.tolist() == [[1.0, 1.0], [1.0, 0.0]]


def test_step_edge_drops_flatness_at_the_edge_only():
    depth = np.full((H, W), 30.0, np.float32)
    depth[:, W // 2:] = 28.0  # a 2 m step (a roof edge)
    flat = cues.flatness(depth, ksize=13)
    assert flat[:, W // 2 - 1: W // 2 + 1].max() < 0.05  # at the edge
    assert flat[:, :W // 2 - 8].min() > 0.999  # beyond the 13 px kernel: untouched
    assert flat[:, W // 2 + 8:].min() > 0.999
    # The drop widens with the kernel: m = 5 is back to ~1 closer to the edge than m = 13.
    assert cues.flatness(depth, ksize=5)[0, W // 2 + 4] > flat[0, W // 2 + 4]
    # Scale invariance: the same scene in relative units gives the same flatness.
    assert np.allclose(cues.flatness(depth * 0.01), flat, atol=1e-5)


def test_tilted_plane_is_flatter_than_a_step():
    a = math.radians(30)
    depth = plane_depth([0.0, -math.sin(a), -math.cos(a)], [0, 0, 30.0], K)
    flat = cues.flatness(depth)
    assert flat.min() > 0.5  # a plane has a uniform, modest gradient in normalised inverse depth
    assert flat.std() < 0.05
    # Gradients are per pixel of a 512-px image, so the same plane at 4x the resolution reads the same.
    big_k = cues.intrinsics((4 * H, 4 * W), hfov_deg=HFOV)
    big = cues.flatness(plane_depth([0.0, -math.sin(a), -math.cos(a)], [0, 0, 30.0], big_k, (4 * H, 4 * W)))
    assert abs(float(np.median(big)) - float(np.median(flat))) < 0.03


def test_invalid_depth_is_masked_and_never_propagates():
    a = math.radians(30)
    normal = np.array([0.0, -math.sin(a), -math.cos(a)])
    depth = plane_depth(normal, [0, 0, 30.0], K)
    bad = depth.copy()
    bad[10:14, 10:14] = np.nan
    bad[40, 40] = 0.0
    bad[60:62, 70:75] = np.inf
    bad[80, 20] = -5.0
    invalid = ~cues.valid_depth_mask(bad)
    assert invalid.sum() == 16 + 1 + 10 + 1
    n = cues.normals_from_depth(bad, K=K, ksize=5)
    assert np.isnan(n[invalid]).all()
    assert np.abs(n[~invalid] - normal).max() < 1e-3  # neighbours of holes keep the exact normal
    stack = cues.dfi(bad, K=K)
    assert np.isfinite(stack).all() and stack.min() >= 0 and stack.max() <= 1
    assert np.allclose(stack[invalid], [0.0, 0.0, 1.0])  # the unsafe-looking fill
    assert np.abs(stack[~invalid, 2] - (1 - math.cos(a))).max() < 1e-3
    # Holes look like steps to flatness (conservative); far from them flatness is the clean value.
    clean = cues.flatness(depth)
    assert stack[12, 16, 1] < clean[12, 16]
    assert abs(stack[90, 90, 1] - clean[90, 90]) < 1e-5
    everything_bad = np.full((8, 8), np.nan, np.float32)
    assert np.allclose(cues.dfi(everything_bad), [0.0, 0.0, 1.0])


def test_normalized_depth_is_inverse_and_scale_invariant():
    depth = np.array([[10.0, 20.0], [40.0, np.nan]], np.float32)
    q = cues.normalized_depth(depth)
    # 1/z = 0.1, 0.05, 0.025 -> min-max -> 1, 1/3, 0; invalid -> 0
    assert np.allclose(q, [[1.0, 1.0 / 3.0], [0.0, 0.0]], atol=1e-6)
    assert np.allclose(cues.normalized_depth(depth * 7.5), q, atol=1e-6)
    assert np.all(cues.normalized_depth(np.full((3, 3), 5.0)) == 0)


@pytest.mark.parametrize("pitch_deg", [20.0, 45.0])
def test_pitched_camera_ground_is_horizontal_with_its_up_vector(pitch_deg):
    cam = Camera.from_fov(W, H, HFOV, altitude_m=30.0, pitch_deg=pitch_deg)
    depth = ground_depth_for(cam)
    assert np.isfinite(depth).all() and depth.min() > 0
    up = cam.up_in_camera()
    assert np.allclose(up, cues.up_from_pitch(pitch_deg))
    stack = cues.dfi(depth, K=cam.K, up=up)
    assert np.abs(stack[..., 2]).max() < 1e-3  # ground is horizontal for the right zenith
    nadir_incl = cues.inclination(cues.normals_from_depth(depth, K=cam.K))
    assert np.median(nadir_incl) == pytest.approx(1 - math.cos(math.radians(pitch_deg)), abs=2e-3)


def test_up_from_pitch_level_camera():
    assert np.allclose(cues.up_from_pitch(0), [0, 0, -1])
    assert np.allclose(cues.up_from_pitch(90), [0, -1, 0])
    with pytest.raises(SafelandError, match="pitch"):
        cues.up_from_pitch(-5)


def test_midair_decoding_roundtrip(tmp_path):
    disp = np.array([[1.0, 2.0, 512.0], [0.0, 2.0 ** -7, np.nan]], np.float16)
    raw = disp.view(np.uint16)
    p = tmp_path / "d.png"
    Image.fromarray(raw).save(p)
    depth = cues.decode_midair_disparity(p)
    assert np.allclose(depth[0], [512.0, 256.0, 1.0])
    assert np.isnan(depth[1, 0]) and np.isnan(depth[1, 2])
    assert depth[1, 1] == pytest.approx(65536.0)  # Mid-Air's sky
    assert np.array_equal(cues.decode_midair_disparity(raw), depth, equal_nan=True)
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(tmp_path / "gray.png")
    with pytest.raises(SafelandError, match="16-bit"):
        cues.decode_midair_disparity(tmp_path / "gray.png")
    with pytest.raises(SafelandError, match="no such"):
        cues.decode_midair_disparity(tmp_path / "missing.png")


def test_read_depth_formats(tmp_path):
    d = np.array([[1.5, 2.0], [0.0, 3.0]], np.float32)
    np.save(tmp_path / "a.npy", d)
    np.savez(tmp_path / "b.npz", depth_m=d * 2)
    Image.fromarray(np.array([[1500, 2000], [0, 3000]], np.uint16)).save(tmp_path / "c.png")
    assert np.array_equal(cues.read_depth(tmp_path / "a.npy"), np.where(d > 0, d, np.nan), equal_nan=True)
    assert cues.read_depth(tmp_path / "b.npz")[0, 1] == pytest.approx(4.0)
    mm = cues.read_depth(tmp_path / "c.png", "png16", scale=0.001)
    assert mm[0, 0] == pytest.approx(1.5) and np.isnan(mm[1, 0])
    (tmp_path / "x.txt").write_text("1")
    with pytest.raises(SafelandError, match="pass fmt"):
        cues.read_depth(tmp_path / "x.txt")
    with pytest.raises(SafelandError, match="fmt 'tiff' is not a depth format"):
        cues.read_depth(tmp_path / "a.npy", "tiff")
    with pytest.raises(SafelandError, match="^scale must be a positive number"):
        cues.read_depth(tmp_path / "a.npy", scale=0)


def test_bad_arrays_raise_safeland_errors():
    with pytest.raises(SafelandError, match="2-D"):
        cues.flatness(np.zeros((4, 4, 3)))
    with pytest.raises(SafelandError, match="odd"):
        cues.flatness(np.ones((8, 8)), ksize=4)
    with pytest.raises(SafelandError, match="H, W, 3"):
        cues.inclination(np.zeros((4, 4)))
    with pytest.raises(SafelandError, match="up"):
        cues.inclination(np.zeros((4, 4, 3)), up=(0, 0, 0))


def test_midair_real_disparity_decodes_to_plausible_depth(midair_root):
    stem = "cloudy_3001_000004"
    depth = cues.decode_midair_disparity(midair_root / "disparity" / f"{stem}.png")
    labels = np.array(Image.open(midair_root / "masks" / f"{stem}.png"))
    assert depth.shape == labels.shape == (1024, 1024)
    sky = labels == 0
    assert sky.mean() > 0.05
    assert np.median(depth[sky]) == pytest.approx(65536.0, rel=1e-3)  # ~65 km
    ground = np.isin(labels, [1, 3, 4, 5, 6])  # water, dirt, vegetation, rocks, road
    med = float(np.median(depth[ground]))
    assert 10.0 < med < 500.0  # tens of metres in front of a low-flying drone
    # The camera looks forward: derived ground normals point up the image (-y) more than at the camera.
    n = cues.normals_from_depth(depth, hfov_deg=cues.MIDAIR_HFOV_DEG, ksize=13)
    ok = ground & np.isfinite(n[..., 0])
    assert np.median(n[ok, 1]) < -0.5
    stack = cues.dfi(depth, hfov_deg=cues.MIDAIR_HFOV_DEG, up=cues.up_from_pitch(90))
    assert np.isfinite(stack).all() and stack.min() >= 0 and stack.max() <= 1
    # Sky is far (normalised inverse depth ~0); ground is nearer.
    assert np.median(stack[sky, 0]) < 0.01 < np.median(stack[ground, 0])
    # Ground is mostly horizontal-ish; the sky "surface" faces the camera, i.e. vertical.
    assert np.median(stack[ground, 2]) < 0.5 < np.median(stack[sky, 2])


def _box_scene() -> np.ndarray:
    depth = np.full((64, 64), 30.0, np.float32)
    depth[20:44, 20:44] = 25.0  # a 5 m high box
    return depth


def test_cli_cues_writes_all_maps(tmp_path):
    np.save(tmp_path / "scene.npy", _box_scene())
    out = tmp_path / "out"
    assert main(["cues", str(tmp_path / "scene.npy"), "--out", str(out), "--npz"]) == 0
    for suffix in ("depth", "flatness", "inclination", "dfi"):
        assert (out / f"scene_{suffix}.png").is_file()
    dfi_img = np.array(Image.open(out / "scene_dfi.png"))
    assert dfi_img.shape == (64, 64, 3)
    flat = np.array(Image.open(out / "scene_flatness.png"))
    assert flat[32, 5] == 255 and flat[32, 20] < 20  # flat far from the box, bumpy on its outline
    depth_img = np.array(Image.open(out / "scene_depth.png"))
    assert depth_img[32, 32] == 255 and depth_img[2, 2] == 0  # box top is nearest
    saved = np.load(out / "scene_dfi.npz")
    assert saved["dfi"].shape == (64, 64, 3)


def test_cli_cues_midair_format(tmp_path, midair_root):
    src = midair_root / "disparity" / "cloudy_3001_000004.png"
    assert main(["cues", str(src), "--out", str(tmp_path), "--format", "midair"]) == 0
    incl = np.array(Image.open(tmp_path / "cloudy_3001_000004_inclination.png"))
    assert incl.shape == (1024, 1024)


def test_cli_cues_keeps_earlier_outputs_unless_overwrite(tmp_path, capsys):
    np.save(tmp_path / "scene.npy", _box_scene())
    out = tmp_path / "out"
    assert main(["cues", str(tmp_path / "scene.npy"), "--out", str(out)]) == 0
    before = (out / "scene_dfi.png").read_bytes()
    (out / "scene_dfi.png").write_bytes(b"mine")
    assert main(["cues", str(tmp_path / "scene.npy"), "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err and (out / "scene_dfi.png").read_bytes() == b"mine"
    assert main(["cues", str(tmp_path / "scene.npy"), "--out", str(out), "--overwrite"]) == 0
    assert (out / "scene_dfi.png").read_bytes() == before
    # a missing input among good ones: refused before anything is written
    assert main(["cues", str(tmp_path / "scene.npy"), str(tmp_path / "gone.npy"), "--out", str(tmp_path / "o2")]) == 2
    assert "gone.npy" in capsys.readouterr().err and not (tmp_path / "o2").exists()
    # a bad file after a good one: every input is read first, so still nothing is written
    (tmp_path / "later.npy").write_bytes(b"not an array")
    assert main(["cues", str(tmp_path / "scene.npy"), str(tmp_path / "later.npy"), "--out", str(tmp_path / "o3")]) == 2
    assert "later.npy" in capsys.readouterr().err and not (tmp_path / "o3").exists()
    np.save(tmp_path / "empty.npy", np.zeros((8, 8)))
    assert main(["cues", str(tmp_path / "scene.npy"), str(tmp_path / "empty.npy"), "--out", str(tmp_path / "o4")]) == 2
    assert "no valid depth" in capsys.readouterr().err and not (tmp_path / "o4").exists()


def test_cli_cues_errors_exit_2(tmp_path, capsys):
    assert main(["cues", str(tmp_path / "nope.npy"), "--out", str(tmp_path)]) == 2
    assert "no such depth file" in capsys.readouterr().err
    np.save(tmp_path / "nan.npy", np.full((8, 8), np.nan))
    assert main(["cues", str(tmp_path / "nan.npy"), "--out", str(tmp_path / "o")]) == 2
    assert "no valid depth" in capsys.readouterr().err
