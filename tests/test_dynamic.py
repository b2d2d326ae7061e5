"""Dynamic safety maps: corridor geometry, combination with the static map, the frame-by-frame object, landing."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from safeland.dynamic.corridors import DynamicSafety, apply_dynamic, corridors, dynamic_score
from safeland.dynamic.egomotion import CameraMotion
from safeland.errors import SafelandError
from safeland.dynamic.forecast.live import LiveForecaster
from safeland.dynamic.forecast.predictors import ConstantVelocity
from safeland.landing import LandingSpec, select_sites
from safeland.types import SafetyMap


def _walker(steps: int = 12, speed: float = 5.0):
    """One agent at (20, 50) walking +x at `speed` px per step, with sigma growing 0.5 px per step."""
    pos = np.array([[20.0, 50.0]])
    path = np.array([[[20.0 + speed * i, 50.0] for i in range(1, steps + 1)]])
    return pos, path, 0.5 * np.arange(1, steps + 1)


def _uniform(h: int, w: int, rank: int = 3) -> SafetyMap:
    ranks = np.full((h, w), rank, np.uint8)
    return SafetyMap(score=np.full((h, w), 0.75, np.float32), ranks=ranks, confidence=np.ones((h, w), np.float32))


def test_corridor_is_a_triangle_widening_with_sigma():
    pos, path, sigma = _walker()
    inside, on_path = corridors((100, 120), pos, path, sigma, radius_px=4, z=2)
    half_width = lambda x: int(inside[:, x].sum()) // 2  # noqa: E731
    assert abs(half_width(20) - 4) <= 1  # the body radius at the current position
    assert abs(half_width(80) - (4 + 2 * 6)) <= 1  # r + z * sigma_12 at the last step (x = 80)
    assert half_width(20) < half_width(50) < half_width(80)
    assert on_path[50, 20:81].all() and not on_path[40].any()
    assert not inside[:, :15].any() and not inside[:, 97:].any()


def test_score_falls_towards_the_path_and_recovers_over_the_falloff():
    pos, path, sigma = _walker()
    score, cap = dynamic_score((100, 120), pos, path, sigma, radius_px=4, z=2, falloff_px=10)
    assert score[50, 50] == 0 and cap[50, 50] == 0  # on the path
    column = score[:, 60]  # half-width there: 4 + 2 * 4 = 12 px
    assert column[50] < column[45] < column[40] <= 0.5 + 1e-6  # inside: rises towards the edge, 0.5 at it
    assert cap[39, 60] == 0 and cap[36, 60] == 2 and cap[26, 60] == 4  # band of 10 px beyond the edge
    assert 0.5 < column[35] < column[32] < 1.0 and column[20] == 1.0
    assert np.abs(np.diff(column)).max() < 0.2  # no step at the corridor's edge
    far = score[:, 110]
    assert (far == 1).all()


def test_apply_dynamic_keeps_the_lower_of_static_and_dynamic():
    pos, path, sigma = _walker()
    static = _uniform(100, 120)
    static.ranks[:5] = 1
    static.score[:5] = 0.2
    static.ranks[:, 100:] = 255  # unknown stays unknown
    dyn = apply_dynamic(static, pos, path, sigma, radius_px=4)
    assert dyn.ranks[50, 50] == 0 and dyn.score[50, 50] == 0
    assert (dyn.ranks[:5, :90] == 1).all() and np.allclose(dyn.score[:5, :90], 0.2)
    assert (dyn.ranks[:, 100:] == 255).all()
    assert dyn.ranks[90, 50] == 3 and dyn.score[90, 50] == pytest.approx(0.75)
    assert dyn.confidence is static.confidence
    # no agents: the static map itself
    same = apply_dynamic(static, np.zeros((0, 2)))
    np.testing.assert_array_equal(same.ranks, static.ranks)


def test_bad_agents_are_one_clear_error():
    static = _uniform(20, 20)
    with pytest.raises(SafelandError, match="paths must be"):
        apply_dynamic(static, [[1, 1], [2, 2]], np.zeros((1, 3, 2)))
    with pytest.raises(SafelandError, match="finite"):
        apply_dynamic(static, [[np.nan, 1]])
    with pytest.raises(SafelandError, match="radius_px"):
        apply_dynamic(static, [[1, 1]], radius_px=0)
    with pytest.raises(SafelandError, match="sigma"):
        apply_dynamic(static, [[1, 1]], np.zeros((1, 2, 2)), sigma_px=[-1.0, 1.0])
    with pytest.raises(SafelandError, match="5-rank"):
        apply_dynamic(SafetyMap(score=np.ones((4, 4)), ranks=np.zeros((4, 4), np.uint8), levels=3), [[1, 1]])
    with pytest.raises(SafelandError, match="gsd_m must be a positive"):
        DynamicSafety(gsd_m=0, forecaster="current")
    with pytest.raises(SafelandError, match="gsd_m=0.25"):  # the forecaster must work in the map's pixels
        DynamicSafety(gsd_m=0.25, forecaster=LiveForecaster(predictor=ConstantVelocity(12), memory=None))


def _walk_towards_the_pad(dyn: DynamicSafety, static: SafetyMap, shift_px_per_step=(0.0, 0.0)):
    """An agent walks +x at 1 m per sample towards a free pad; the camera may drift by `shift_px_per_step`."""
    update = None
    for k in range(8):
        shift = np.array(shift_px_per_step) * k
        H = np.array([[1, 0, shift[0]], [0, 1, shift[1]], [0, 0, 1]], float)  # reference -> current image
        centre = np.array([[10.0 + 4 * k, 40.0]]) + shift  # 4 px = 1 m per sample at 0.25 m/px
        step = np.array([[1, 0, shift_px_per_step[0]], [0, 1, shift_px_per_step[1]], [0, 0, 1]], float)
        motion = CameraMotion(frame_index=k, H_prev_to_cur=step if k else np.eye(3), H_ref_to_cur=H,
                              reference_index=0, reliable=k > 0)
        update = dyn.update(k, static, [7], centre, motion=motion)
    return update


def test_a_walker_heading_for_the_only_pad_closes_it():
    """Static map: one free pad ahead of a walker. The snapshot keeps it; the forecast corridor closes it."""
    static = _uniform(80, 120, rank=0)
    static.ranks[30:50, 60:80] = 4  # a 5 x 5 m very safe pad at x 60..80, the walker's line y = 40
    static.score[30:50, 60:80] = 1.0
    cv = ConstantVelocity(12, sigma=np.full(12, 0.5))  # px, as fed to the live forecaster
    snapshot = _walk_towards_the_pad(DynamicSafety(gsd_m=0.25, forecaster="current", radius_m=0.5), static)
    forecast = _walk_towards_the_pad(DynamicSafety(gsd_m=0.25, radius_m=0.5, forecaster=LiveForecaster(
        predictor=cv, memory=None, gsd_m=0.25)), static)
    kwargs = dict(gsd_m=0.25, footprint_m=1.5, margin_m=0.25, mode="nominal", top_k=1)
    assert select_sites(snapshot.map, LandingSpec(**kwargs)).best is not None  # the agent is still 6 m from the pad
    assert forecast.forecast.mean[0, -1, 0] == pytest.approx(38 + 4 * 12)  # the line runs through the pad
    refused = select_sites(forecast.map, LandingSpec(**kwargs))
    assert refused.best is None and refused.refusal


def test_camera_motion_is_compensated():
    """The same walk under a camera drifting 3 px per sample: the corridor is the drift-free one, shifted."""
    static = _uniform(80, 160)
    cv = ConstantVelocity(12, sigma=np.full(12, 0.5))
    make = lambda: DynamicSafety(gsd_m=0.25, radius_m=0.5, forecaster=LiveForecaster(  # noqa: E731
        predictor=cv, memory=None, gsd_m=0.25))
    still = _walk_towards_the_pad(make(), static)
    moving = _walk_towards_the_pad(make(), static, shift_px_per_step=(3.0, 0.0))
    np.testing.assert_allclose(moving.forecast.mean, still.forecast.mean + [21.0, 0.0], atol=1e-6)
    differ = moving.map.ranks[:, 21:] != still.map.ranks[:, :-21]
    assert differ.mean() < 1e-3  # the same corridor, 21 px on (up to a few pixels of rounding at its edge)


@pytest.mark.filterwarnings("ignore")
def test_forecast_corridors_keep_landings_clear_on_real_sdd(shared_data):
    """benchmarks/dynamic_landing.py on one held-out SDD video (7 requests): ignoring the people makes most
    landings intruded; drawing them (now, or as forecast corridors) makes none of these intruded."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import dynamic_landing as bench

    root = shared_data / "trajectories" / "sdd"
    args = bench.main.__globals__["argparse"].Namespace(window_m=12.0, cell_m=0.25, footprint_m=1.5, margin_m=0.5,
                                                        radius_m=0.5, horizon=12, every=5)
    res = bench.run_video("quad/video3", root, args, bench.calibrated_cv(root, 8, 12), np.random.default_rng([0, 2]))
    assert res["none"]["requests"] == res["seq2seq"]["requests"] >= 5
    assert res["none"]["intruded"] >= 0.5 * res["none"]["sites"]
    for m in ("current", "cv", "seq2seq"):
        assert res[m]["intruded"] == 0, m
    for m in ("current", "seq2seq"):  # constant velocity's wide sigma closes most windows (docs/dynamic.md)
        assert res[m]["sites"] >= 0.8 * res[m]["requests"], m


# ---------------------------------------------------------------- the `safeland dynamic` command


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A simulated nadir flight (16 frames at 2.5 fps, 25 m): frames, its agents' boxes as a tracker result."""
    from PIL import Image

    from safeland.sim import simulate_sequence
    from safeland.dynamic.track import write_mot

    root = tmp_path_factory.mktemp("flight")
    scen = simulate_sequence(seed=3, n_frames=16, fps=2.5, size_px=(320, 240), altitude_m=25.0)
    (root / "img1").mkdir()
    rows = []
    for t, fr in enumerate(scen.frames):
        Image.fromarray(fr.rgb).save(root / "img1" / f"{t + 1:06d}.png")
        for a in scen.agents:
            b = a.boxes_xyxy[t]
            if np.isfinite(b).all() and a.visible_px[t] >= 10:
                rows.append((t + 1, a.agent_id, b[0], b[1], b[2] - b[0], b[3] - b[1]))
    r = np.array(rows, float)
    write_mot(root / "tracks.txt", r[:, 0].astype(int), r[:, 1].astype(int), r[:, 2:6], np.ones(len(r)))
    cam = scen.frames[0].camera
    return {"root": root, "gsd": cam.altitude_m / cam.fx_px, "rows": r}


def _run(flight, out, *extra):
    from safeland.cli import main

    return main(["dynamic", "--tracks", str(flight["root"] / "tracks.txt"), "--images", str(flight["root"] / "img1"),
                 "--out", str(out), "--gsd-m", f"{flight['gsd']:.5f}", "--model", "none", "--no-progress", *extra])


def test_cli_dynamic_writes_maps_with_forecast_corridors(flight, tmp_path):
    assert _run(flight, tmp_path / "o", "--every", "5", "--sites", "--footprint-m", "1.5") == 0
    names = sorted(p.name for p in (tmp_path / "o").iterdir())
    frames = sorted({n[:6] for n in names})
    assert frames == ["000001", "000006", "000011", "000016"]  # every 5th sample
    assert len(names) == 4 * 5  # ranks, overlay, npz, sites json + png per written sample
    last = np.load(tmp_path / "o" / "000016_dynamic.npz")
    rows = flight["rows"][flight["rows"][:, 0] == 16]
    assert sorted(last["track_ids"].tolist()) == sorted(rows[:, 1].astype(int).tolist())
    paths = last["forecast_px"]
    assert paths.shape == (len(rows), 12, 2) and last["forecast_sigma_px"].size > 0
    h, w = last["ranks"].shape
    for path in paths:  # every forecast position inside the frame is very unsafe on the dynamic map
        for x, y in np.round(path).astype(int):
            if 0 <= x < w and 0 <= y < h:
                assert last["ranks"][y, x] == 0
    doc = __import__("json").loads((tmp_path / "o" / "000016_sites.json").read_text())
    x, y = (int(round(v)) for v in doc["sites"][0]["center_px"])
    assert last["ranks"][y, x] >= 3  # the chosen site is off every corridor and band
    # the refusal on unfamiliar ground is a `map --sites` option for now: dynamic says so instead of ignoring it
    assert _run(flight, tmp_path / "d", "--every", "5", "--sites", "--footprint-m", "1.5",
                "--max-disagreement", "0.2") == 2
    # agents where they stand: only discs, so fewer very unsafe pixels than with the forecast corridors
    assert _run(flight, tmp_path / "c", "--every", "5", "--forecaster", "current") == 0
    now = np.load(tmp_path / "c" / "000016_dynamic.npz")
    assert (now["ranks"] == 0).sum() < 0.5 * (last["ranks"] == 0).sum()


def test_cli_dynamic_with_a_model_and_ego_motion(flight, tmp_path):
    from tiny import write_tiny_checkpoint

    ckpt = write_tiny_checkpoint(tmp_path / "tiny.pt", resize_short_px=64)
    from safeland.cli import main

    rc = main(["dynamic", "--tracks", str(flight["root"] / "tracks.txt"), "--images", str(flight["root"] / "img1"),
               "--out", str(tmp_path / "m"), "--altitude-m", "25", "--fov-deg", "60", "--model", str(ckpt),
               "--every", "15", "--no-progress"])
    assert rc == 0
    m = np.load(tmp_path / "m" / "000016_dynamic.npz")
    assert m["ranks"].shape == (240, 320) and m["ranks"].max() <= 4 and (m["ranks"] == 0).any()
    # the same static model exported to ONNX gives the same dynamic map
    pytest.importorskip("onnxruntime")
    assert main(["export", "--model", str(ckpt), "--onnx", str(tmp_path / "tiny.onnx")]) == 0
    rc = main(["dynamic", "--tracks", str(flight["root"] / "tracks.txt"), "--images", str(flight["root"] / "img1"),
               "--out", str(tmp_path / "x"), "--altitude-m", "25", "--fov-deg", "60", "--model",
               str(tmp_path / "tiny.onnx"), "--backend", "onnx", "--every", "15", "--no-progress"])
    assert rc == 0
    x = np.load(tmp_path / "x" / "000016_dynamic.npz")
    assert (x["ranks"] != m["ranks"]).mean() < 1e-3
    # a cautious rank threshold can only lower ranks
    assert main(["dynamic", "--tracks", str(flight["root"] / "tracks.txt"), "--images", str(flight["root"] / "img1"),
                 "--out", str(tmp_path / "c"), "--altitude-m", "25", "--fov-deg", "60", "--model", str(ckpt),
                 "--rank-threshold", "0.75", "--every", "15", "--no-progress"]) == 0
    assert (np.load(tmp_path / "c" / "000016_dynamic.npz")["ranks"] <= m["ranks"]).all()


def test_cli_dynamic_refuses_bad_input_and_keeps_outputs(flight, tmp_path, capsys):
    out = tmp_path / "o"
    assert _run(flight, out, "--every", "20") == 0
    before = (out / "000001_dynamic.npz").read_bytes()
    assert _run(flight, out, "--every", "20") == 2  # an earlier run's outputs are kept
    assert "--overwrite" in capsys.readouterr().err and (out / "000001_dynamic.npz").read_bytes() == before
    dets = tmp_path / "dets.txt"
    dets.write_text("1,-1,10,10,5,5,0.9,-1,-1,-1\n")
    for extra, message in ((["--tracks", str(dets)], "detection file"), (["--frame-step", "0"], "--frame-step"),
                           (["--pitch-deg", "20"], "nadir"), (["--sites", "--top-k", "0"], "--top-k")):
        assert _run(flight, tmp_path / "bad", *extra) == 2, extra
        assert message in capsys.readouterr().err, extra
        assert not (tmp_path / "bad").exists(), extra
    from safeland.cli import main

    assert main(["dynamic", "--tracks", str(flight["root"] / "tracks.txt"), "--images", str(flight["root"] / "img1"),
                 "--out", str(tmp_path / "bad"), "--model", "none"]) == 2
    assert "ground scale" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    # a corrupt last frame is found before the first map is written
    import shutil

    frames = tmp_path / "frames"
    shutil.copytree(flight["root"] / "img1", frames)
    (frames / "000016.png").write_bytes(b"not a png")
    assert main(["dynamic", "--tracks", str(flight["root"] / "tracks.txt"), "--images", str(frames), "--out",
                 str(tmp_path / "bad"), "--model", "none", "--gsd-m", "0.09"]) == 2
    assert "000016.png" in capsys.readouterr().err and not (tmp_path / "bad").exists()


def test_dynamic_score_in_the_corridors_box_equals_the_whole_map_computation_and_repeats_exactly():
    """dynamic_score works in the corridors' bounding box (grown by the falloff) with exact distances: the same map
    as the module docstring's formulas over the whole map with scipy's exact distance transform, bit for bit on
    every call (OpenCV's transform alone varies in its last bit with its thread split)."""
    from scipy import ndimage

    from safeland.dynamic.corridors import CORRIDOR_RANK, EDGE_SCORE, FALLOFF_RANK

    rng = np.random.default_rng(3)
    for i in range(60):
        h, w = int(rng.integers(40, 300)), int(rng.integers(40, 500))
        n, steps = int(rng.integers(1, 5)), int(rng.integers(0, 10))
        pos = rng.uniform(-30, [w + 30, h + 30], (n, 2))
        paths = pos[:, None] + np.cumsum(rng.normal(0, 8, (n, steps, 2)), axis=1)
        sigma = np.abs(rng.normal(0, 3, (n, steps)))
        radius, falloff = float(rng.uniform(2, 25)), (None if i % 2 else float(rng.uniform(2, 50)))
        score, cap = dynamic_score((h, w), pos, paths, sigma, radius, 2.0, falloff)
        again = dynamic_score((h, w), pos, paths, sigma, radius, 2.0, falloff)
        assert np.array_equal(score, again[0]) and np.array_equal(cap, again[1])
        inside, path = corridors((h, w), pos, paths, sigma, radius, 2.0)
        f = 2 * radius if falloff is None else falloff
        to_edge, outside = ndimage.distance_transform_edt(inside), ndimage.distance_transform_edt(~inside)
        to_path = ndimage.distance_transform_edt(~path) if path.any() else np.zeros((h, w))
        ref = np.minimum(1.0, EDGE_SCORE + (1 - EDGE_SCORE) * outside / f)
        ref[inside] = (EDGE_SCORE * to_path / np.maximum(to_path + to_edge, 1e-6))[inside]
        ref_cap = np.where(inside, CORRIDOR_RANK, np.where(outside < f, FALLOFF_RANK, 4))
        if inside.any():
            np.testing.assert_allclose(score, ref, atol=2e-6)
            assert np.array_equal(cap, ref_cap)
        else:
            assert (score == 1).all() and (cap == 4).all()
