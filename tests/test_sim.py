"""Simulator: determinism, depth / normals / labels / height-field consistency, exact homographies, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image

from safeland.static import cues
from safeland.cli import main
from safeland.errors import SafelandError
from safeland.sim import (class_colors, generate_scene, ranks_from_ids, render_scene, sim_label_map,
                          simulate_sequence)
from safeland.sim import world as W
from safeland.types import Camera

GROUND = [W.ROAD, W.PATH, W.GRASS, W.PAVEMENT, W.WATER]


@pytest.fixture(scope="module")
def nadir():
    return render_scene(seed=0, size_px=(256, 256), altitude_m=30.0)


@pytest.fixture(scope="module")
def sequence():
    return simulate_sequence(seed=1, n_frames=4, fps=5.0, size_px=(192, 160), altitude_m=25.0, pitch_deg=15.0,
                             velocity_mps=(2.0, 1.0), yaw_rate_dps=6.0, climb_mps=-1.0, n_people=8, n_cars=3)


def test_label_map_json_matches_ids_and_ranks():
    lm = sim_label_map()
    assert lm["name"] == "sim" and lm["ignore"] == []
    by_name = {c["name"]: c for c in lm["classes"]}
    assert [by_name[n]["id"] for n in ("sky", "road", "path", "grass", "pavement", "water", "tree", "roof", "wall",
                                       "car", "person")] == list(range(11))
    expected_rank = {"grass": 4, "pavement": 4, "road": 3, "path": 3, "roof": 2, "tree": 1, "wall": 1, "car": 1,
                     "person": 0, "water": 0, "sky": 0}
    assert {n: c["rank"] for n, c in by_name.items()} == expected_rank
    assert len({tuple(c["color"]) for c in lm["classes"]}) == 11  # distinct colours
    ids = np.arange(11, dtype=np.uint8)
    assert ranks_from_ids(ids).tolist() == [c["rank"] for c in sorted(lm["classes"], key=lambda c: c["id"])]
    assert ranks_from_ids(np.array([200], np.uint8))[0] == 255
    assert class_colors()[W.ROAD].tolist() == by_name["road"]["color"]


def test_label_map_loads_through_safeland_labels():
    labels = pytest.importorskip("safeland.labels")
    get = getattr(labels, "get_label_map", None)
    if get is None:
        pytest.skip("safeland.labels.get_label_map not available yet")
    lm = get("sim")
    lut = lm.id_lut(5)
    assert np.array_equal(lut[:11], ranks_from_ids(np.arange(11, dtype=np.uint8)))


def test_frame_arrays_shapes_and_types(nadir):
    f = nadir
    assert f.rgb.shape == (256, 256, 3) and f.rgb.dtype == np.uint8
    assert f.class_ids.dtype == np.uint8 and f.ranks.dtype == np.uint8
    assert f.depth_m.dtype == np.float32 and f.normals.shape == (256, 256, 3) and f.normals.dtype == np.float32
    assert f.instance_ids.dtype == np.int32
    assert np.array_equal(f.ranks, ranks_from_ids(f.class_ids))
    # Texture: feature matchers need local contrast on the ground, not flat colour fills.
    gray = f.rgb.astype(np.float32).mean(-1)
    assert np.abs(np.diff(gray, axis=1)).mean() > 2.0


def test_colours_are_plausible_per_class():
    f = render_scene(seed=0, size_px=(256, 256), altitude_m=60.0)  # wider view: every ground class
    rgb = f.rgb.astype(np.float32)
    mean = {k: rgb[(f.class_ids == k) & (f.instance_ids == 0)].mean(0) for k in GROUND
            if ((f.class_ids == k) & (f.instance_ids == 0)).sum() > 50}
    g = mean[W.GRASS]
    assert g[1] > g[0] and g[1] > g[2]  # grass is green
    r = mean[W.ROAD]
    assert np.ptp(r) < 20 and r.mean() < 110  # asphalt: dark gray
    if W.WATER in mean:
        assert mean[W.WATER][2] > mean[W.WATER][0]  # water: bluish
    if W.PAVEMENT in mean:
        assert mean[W.PAVEMENT].mean() > r.mean() + 40  # pavement lighter than the road
    trees = rgb[f.class_ids == W.TREE]
    assert trees.size and (trees[:, 1] > trees[:, 0]).mean() > 0.9


def test_same_seed_same_frame_other_seed_differs(nadir):
    again = render_scene(seed=0, size_px=(256, 256), altitude_m=30.0)
    for name in ("rgb", "class_ids", "depth_m", "instance_ids"):
        assert np.array_equal(getattr(again, name), getattr(nadir, name)), name
    # A fresh generation (not the cache) gives the same world bit for bit.
    fresh = W._generate_scene_cached.__wrapped__(0, 80.0, 0.1)
    cached = generate_scene(0)
    assert np.array_equal(fresh.ground_class, cached.ground_class)
    assert np.array_equal(fresh.ground_albedo, cached.ground_albedo)
    assert len(fresh.solids) == len(cached.solids)
    assert all(np.array_equal(a.aabb, b.aabb) for a, b in zip(fresh.solids, cached.solids))
    other = render_scene(seed=5, size_px=(256, 256), altitude_m=30.0)
    assert not np.array_equal(other.class_ids, nadir.class_ids)


def test_nadir_has_no_sky_and_ground_depth_is_altitude(nadir):
    f = nadir
    assert not (f.class_ids == W.SKY).any()
    assert np.isfinite(f.depth_m).all() and np.isfinite(f.normals).all()
    ground = np.isin(f.class_ids, GROUND) & (f.instance_ids == 0)
    assert ground.mean() > 0.3
    # Nadir camera over flat ground: z-depth equals the altitude and normals face straight up (-z).
    assert np.abs(f.depth_m[ground] - 30.0).max() < 1e-3
    assert np.abs(f.normals[ground] - [0.0, 0.0, -1.0]).max() < 1e-5
    # The seed-0 view has a road, grass and a building (placed near the origin on purpose).
    present = set(np.unique(f.class_ids).tolist())
    assert {W.ROAD, W.GRASS, W.ROOF} <= present
    assert np.all(f.depth_m[f.instance_ids > 0] < 30.0)  # solids stand above the ground


def test_normals_from_depth_match_rendered_normals_on_flat_areas(nadir):
    f = nadir
    est = cues.normals_from_depth(f.depth_m, K=f.camera.K, ksize=3)
    # Flat areas: pixels whose 5x5 neighbourhood has one rendered normal (plane faces, ground).
    import cv2

    spread = np.zeros(f.depth_m.shape, np.float32)
    for c in range(3):
        ch = f.normals[..., c]
        spread = np.maximum(spread, cv2.dilate(ch, np.ones((5, 5))) - cv2.erode(ch, np.ones((5, 5))))
    flat = spread < 1e-4
    flat[:3], flat[-3:], flat[:, :3], flat[:, -3:] = False, False, False, False
    cos = np.sum(est[flat] * f.normals[flat], axis=-1)
    assert flat.sum() > 0.5 * flat.size
    assert np.quantile(cos, 0.999) > math.cos(math.radians(0.5))
    assert np.mean(cos > math.cos(math.radians(2.0))) > 0.995
    roofs = flat & (f.class_ids == W.ROOF)
    if roofs.any():
        assert np.median(np.sum(est[roofs] * f.normals[roofs], axis=-1)) > math.cos(math.radians(1.0))


def test_roofs_slope_walls_vertical_ground_level(nadir):
    f = nadir
    incl = cues.inclination(f.normals, f.up_in_camera())
    assert np.abs(incl[np.isin(f.class_ids, GROUND)]).max() < 1e-5
    roof = incl[f.class_ids == W.ROOF]
    assert (roof > 0.05).mean() > 0.3  # gable/hip roofs of 20-40 degrees: 1 - cos in 0.06..0.23
    assert roof.max() < 1 - math.cos(math.radians(41))
    wall = incl[f.class_ids == W.WALL]
    assert wall.size and np.abs(wall - 1.0).max() < 1e-5
    # Depth-derived DFI agrees: roofs look less horizontal than open ground.
    d = cues.dfi(f.depth_m, K=f.camera.K, up=f.up_in_camera())
    grass = (f.class_ids == W.GRASS) & (f.instance_ids == 0)
    assert np.median(d[grass, 2]) < 0.01 and np.median(d[f.class_ids == W.ROOF, 2]) > 0.05


def test_static_shadows_darken_the_ground(nadir):
    scene = nadir.world
    assert 0.01 < (scene.shadow > 0).mean() < 0.5
    grass = scene.ground_class == W.GRASS
    lum = scene.ground_albedo.astype(np.float32).mean(-1)
    shaded = grass & (scene.shadow == 255)
    lit = grass & (scene.shadow == 0)
    # 45 % darker in full shadow (texture noise averages out over many cells).
    assert np.mean(lum[shaded]) / np.mean(lum[lit]) == pytest.approx(1 - W.SHADOW_DEPTH, abs=0.05)
    # Each shadow lies on the side away from the sun: the shadowed cells around a building are displaced
    # from its footprint along -sun.
    b = max((s for s in scene.solids if s.kind == "building"), key=lambda s: s.info["ridge_m"])
    c = np.asarray(b.info["center_m"])
    tip = c - scene.sun[:2] / scene.sun[2] * (b.info["ridge_m"] * 0.9)  # where the roof's shadow falls
    col, row = (int(round(v)) for v in scene.cell_of(*tip))
    assert scene.shadow[row, col] == 255
    far = c + scene.sun[:2] / np.linalg.norm(scene.sun[:2]) * (max(b.info["size_m"]) / 2 + 1.0)  # sunny side
    col, row = (int(round(v)) for v in scene.cell_of(*far))
    assert scene.shadow[row, col] == 0 or scene.ground_class[row, col] != W.GRASS


def test_depth_matches_height_field(nadir):
    f = nadir
    rows, cols = np.nonzero(np.isfinite(f.depth_m))
    pts = f.backproject(cols, rows)
    up = (f.normals.reshape(-1, 3) @ f.up_in_camera())[rows * f.depth_m.shape[1] + cols]
    tops = up > 0.3  # surfaces seen from above: their height is the height field's
    h = f.world.height_at(pts[tops, 0], pts[tops, 1])
    err = np.abs(h - pts[tops, 2])
    assert np.mean(err < 0.02) > 0.95
    # The only other case: ground seen obliquely under the overhang of a raised tree crown.
    off = pts[tops][err >= 0.02]
    crowns = [s for s in f.world.solids if s.kind == "tree"]
    under = np.zeros(len(off), bool)
    for s in crowns:
        under |= np.hypot(off[:, 0] - s.center[0], off[:, 1] - s.center[1]) <= s.radii[0]
    assert under.all() and np.abs(off[:, 2]).max() < 1e-3
    # Labels agree with geometry: ground pixels lie on Z = 0, solids above it.
    ground = (f.instance_ids.ravel()[rows * 256 + cols] == 0)
    assert np.abs(pts[ground, 2]).max() < 1e-3
    assert pts[~ground, 2].min() > -1e-3


def test_pitched_camera_ground_and_sky():
    f = render_scene(seed=0, size_px=(160, 128), altitude_m=40.0, pitch_deg=30.0, hfov_deg=70.0)
    assert not (f.class_ids == W.SKY).any()  # 30 + half of the vertical fov stays below the horizon
    ground = (f.instance_ids == 0)
    pts = f.backproject(*np.nonzero(ground)[::-1])
    assert np.abs(pts[:, 2]).max() < 2e-3
    incl = cues.inclination(f.normals, f.up_in_camera())
    assert incl[ground].max() < 1e-5
    # The nadir zenith would read the ground as tilted by the pitch.
    assert np.median(cues.inclination(f.normals)[ground]) == pytest.approx(1 - math.cos(math.radians(30)), abs=1e-4)
    high = render_scene(seed=0, size_px=(128, 128), altitude_m=30.0, pitch_deg=80.0, hfov_deg=60.0)
    sky = high.class_ids == W.SKY
    assert sky.any() and sky[0].all() and not sky[-1].any()  # sky at the image top
    assert np.isinf(high.depth_m[sky]).all() and np.isnan(high.normals[sky]).all()
    assert (high.ranks[sky] == 0).all()


def test_camera_argument_and_bad_input():
    cam = Camera.from_fov(64, 48, 50.0, altitude_m=20.0)
    f = render_scene(seed=0, camera=cam)
    assert f.rgb.shape == (48, 64, 3) and f.camera.altitude_m == 20.0
    with pytest.raises(SafelandError, match="pitch"):
        render_scene(seed=0, size_px=32, pitch_deg=95.0)
    with pytest.raises(SafelandError, match="size"):
        render_scene(seed=0, size_px=(4, 4))
    with pytest.raises(SafelandError, match="altitude"):
        render_scene(seed=0, size_px=32, altitude_m=-3.0)
    from safeland.sim import render_view

    scene = generate_scene(0)
    tall = max((s for s in scene.solids if s.kind == "building"), key=lambda s: s.info["eave_m"])
    x, y = tall.info["center_m"]
    with pytest.raises(SafelandError, match="inside a building"):
        render_view(scene, cam, (x, y, tall.info["eave_m"] / 2))


def _ground_samples(frame, n=1500, seed=0):
    ok = (frame.instance_ids == 0) & np.isin(frame.class_ids, GROUND)
    rows, cols = np.nonzero(ok)
    idx = np.random.default_rng(seed).choice(rows.size, size=min(n, rows.size), replace=False)
    return cols[idx].astype(np.float64), rows[idx].astype(np.float64)


def test_homography_maps_ground_exactly(sequence):
    sc = sequence
    assert sc.homographies_to_next.shape == (3, 3, 3) and sc.homographies_to_first.shape == (4, 3, 3)
    assert np.allclose(sc.homographies_to_first[0], np.eye(3))
    for t in range(3):
        f0, f1, H = sc.frames[t], sc.frames[t + 1], sc.homographies_to_next[t]
        x, y = _ground_samples(f0)
        world = f0.backproject(x, y)  # from the rendered depth
        assert np.abs(world[:, 2]).max() < 1e-3
        q = H @ np.stack([x, y, np.ones_like(x)])
        q = (q[:2] / q[2]).T
        uv, z = f1.project(world)
        assert np.abs(q - uv).max() < 1e-3  # sub-pixel: 1/1000 px
        # The renderer agrees: where the mapped point lands on unoccluded ground in t+1, the world point there
        # is the same one (to within the pixel's footprint on the ground).
        inside = (q[:, 0] > 0) & (q[:, 0] < 191) & (q[:, 1] > 0) & (q[:, 1] < 159)
        qi = np.round(q[inside]).astype(int)
        still_ground = f1.instance_ids[qi[:, 1], qi[:, 0]] == 0
        w1 = f1.backproject(qi[still_ground, 0], qi[still_ground, 1])
        gsd = f1.position_m[2] / f1.camera.fx_px / math.cos(math.radians(40))
        assert np.abs(w1[:, :2] - world[inside][still_ground, :2]).max() < 1.0 * gsd
        same_class = f1.class_ids[qi[:, 1], qi[:, 0]] == f0.class_ids[y.astype(int), x.astype(int)][inside]
        assert same_class[still_ground].mean() > 0.97
    # frame -> first composes the consecutive homographies.
    for t in range(1, 4):
        composed = sc.homographies_to_first[t - 1] @ np.linalg.inv(sc.homographies_to_next[t - 1])
        assert np.allclose(composed / composed[2, 2], sc.homographies_to_first[t], atol=1e-9, rtol=1e-7)


def test_camera_moves_as_requested(sequence):
    f = sequence.frames
    assert np.allclose(f[1].position_m - f[0].position_m, [2.0 / 5, 1.0 / 5, -1.0 / 5])
    assert f[2].yaw_deg == pytest.approx(2 * 6.0 / 5)
    assert all(fr.world is f[0].world for fr in f)  # static background shared


def test_agents_move_along_lanes_and_boxes_match_pixels(sequence):
    sc = sequence
    assert {a.kind for a in sc.agents} == {"car", "person"} and len(sc.agents) == 11
    seen = 0
    for a in sc.agents:
        step = np.linalg.norm(np.diff(a.positions_m, axis=0), axis=1)
        assert np.allclose(step, a.speed_mps / sc.fps)
        lo, hi = (4.0, 9.0) if a.kind == "car" else (0.9, 1.6)
        assert lo <= a.speed_mps <= hi
        for t, f in enumerate(sc.frames):
            mask = f.instance_ids == a.agent_id
            assert mask.sum() == a.visible_px[t]
            if a.visible_px[t] == 0:
                assert np.isnan(a.boxes_xyxy[t]).all()
                continue
            seen += 1
            rows, cols = np.nonzero(mask)
            x1, y1, x2, y2 = a.boxes_xyxy[t]
            assert (x1, y1, x2, y2) == (cols.min() - 0.5, rows.min() - 0.5, cols.max() + 0.5, rows.max() + 0.5)
            # Its pixels back-project onto its body at that frame's world position.
            pts = f.backproject(cols, rows)
            reach = 2.4 if a.kind == "car" else 0.3
            assert np.linalg.norm(pts[:, :2] - a.positions_m[t], axis=1).max() < reach
            assert pts[:, 2].max() < (1.5 if a.kind == "car" else 1.9) + 1e-3
            assert set(np.unique(f.class_ids[mask])) == {W.CAR if a.kind == "car" else W.PERSON}
    assert seen >= 8  # most agents start near the camera track


def test_sequence_is_deterministic(sequence):
    again = simulate_sequence(seed=1, n_frames=4, fps=5.0, size_px=(192, 160), altitude_m=25.0, pitch_deg=15.0,
                              velocity_mps=(2.0, 1.0), yaw_rate_dps=6.0, climb_mps=-1.0, n_people=8, n_cars=3)
    assert np.array_equal(again.frames[1].rgb, sequence.frames[1].rgb)
    assert all(np.array_equal(a.positions_m, b.positions_m) and np.array_equal(a.boxes_xyxy, b.boxes_xyxy, equal_nan=True)
               for a, b in zip(again.agents, sequence.agents))


def test_sequence_bad_arguments():
    with pytest.raises(SafelandError, match="frames"):
        simulate_sequence(n_frames=0)
    with pytest.raises(SafelandError, match="climb"):
        simulate_sequence(n_frames=50, fps=1.0, climb_mps=-2.0, size_px=32)


def test_cli_sim_single_frame(tmp_path):
    out = tmp_path / "one"
    assert main(["sim", "--out", str(out), "--size", "64", "48", "--seed", "2", "--format", "png"]) == 0
    rgb = np.array(Image.open(out / "frame_0000_rgb.png"))
    ids = np.array(Image.open(out / "frame_0000_ids.png"))
    ranks = np.array(Image.open(out / "frame_0000_ranks.png"))
    depth_cm = np.array(Image.open(out / "frame_0000_depth_cm.png"))
    assert rgb.shape == (48, 64, 3) and ids.shape == (48, 64)
    assert np.array_equal(ranks, ranks_from_ids(ids))
    frame = render_scene(seed=2, size_px=(64, 48))
    assert np.array_equal(depth_cm, np.round(frame.depth_m * 100).astype(np.uint16))
    meta = json.loads((out / "scene.json").read_text())
    assert meta["label_map"] == "sim" and meta["camera"]["width_px"] == 64
    # The depth written by sim feeds the cues command.
    assert main(["cues", str(out / "frame_0000_depth_cm.png"), "--out", str(tmp_path / "cues"),
                 "--format", "png16", "--scale", "0.01"]) == 0
    assert (tmp_path / "cues" / "frame_0000_depth_cm_dfi.png").is_file()


def test_cli_sim_sequence(tmp_path):
    out = tmp_path / "seq"
    assert main(["sim", "--out", str(out), "--frames", "3", "--size", "96", "--people", "3", "--cars", "1",
                 "--fps", "5"]) == 0
    meta = json.loads((out / "sequence.json").read_text())
    assert meta["n_frames"] == 3 and len(meta["homographies_to_next"]) == 2 and len(meta["agents"]) == 4
    geo = np.load(out / "frame_0002_geometry.npz")
    assert geo["depth_m"].shape == (96, 96) and geo["normals"].shape == (96, 96, 3)
    H = np.array(meta["homographies_to_first"][2])
    assert H.shape == (3, 3) and H[2, 2] == pytest.approx(1.0)


def test_cli_sim_errors_exit_2(tmp_path, capsys):
    assert main(["sim", "--out", str(tmp_path), "--pitch-deg", "95", "--size", "32"]) == 2
    assert "pitch" in capsys.readouterr().err
    assert main(["sim", "--out", str(tmp_path), "--frames", "0"]) == 2


def test_cli_sim_keeps_an_earlier_run_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sim", "--out", str(out), "--size", "32"]) == 0
    (out / "frame_0000_rgb.png").write_bytes(b"mine")
    assert main(["sim", "--out", str(out), "--size", "32", "--seed", "1"]) == 2
    assert "--overwrite" in capsys.readouterr().err and (out / "frame_0000_rgb.png").read_bytes() == b"mine"
    assert main(["sim", "--out", str(out), "--size", "32", "--seed", "1", "--overwrite"]) == 0
    assert (out / "frame_0000_rgb.png").read_bytes() != b"mine"
    # invalid arguments create nothing
    assert main(["sim", "--out", str(tmp_path / "bad"), "--pitch-deg", "95", "--size", "32"]) == 2
    assert not (tmp_path / "bad").exists()
