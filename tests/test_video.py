"""safeland.dynamic.video: VideoSafety (the whole chain on a moving camera with a walking agent), the static map carried and
smoothed between refreshes, site hysteresis, and `safeland video` (outputs, schema, bad input)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from safeland.cli import main as cli
from safeland.dynamic.detect import Detector
from safeland.dynamic.egomotion import CameraMotion
from safeland.errors import SafelandError
from safeland.dynamic.forecast.live import LiveForecaster
from safeland.dynamic.forecast.predictors import ConstantVelocity
from safeland.landing import LandingSpec, select_sites
from safeland.types import SafetyMap
from safeland.dynamic.video import SiteKeeper, StaticMapCarrier, VideoSafety
from test_detect import BlobRunner, tiny_detector_checkpoint

GSD, FPS = 0.05, 5.0
SHIFT = np.array([4.0, 3.0])  # the camera's motion: the ground moves by -SHIFT image pixels per frame
LANDING = dict(footprint_m=1.5, margin_m=0.5)


def _ground(seed: int = 0) -> np.ndarray:
    """A textured ground, darker than the stand-in detector's threshold (only the agent is bright)."""
    rng = np.random.default_rng(seed)
    return cv2.resize((rng.random((120, 200, 3)) * 110).astype(np.uint8), (1000, 600), interpolation=cv2.INTER_CUBIC)


def _agent_box(k: int) -> tuple[int, int, int, int]:
    """A 1 m agent (20 px) walking right across the image, 3 px per frame: 7 px = 0.35 m per frame over the ground,
    on a course that crosses the ground point below the camera at frame 0 about 16 frames later."""
    x = 40 + 3 * k
    return x, 62, x + 20, 82


def _flight(n: int) -> list[np.ndarray]:
    tex = _ground()
    frames = []
    for k in range(n):
        dx, dy = (SHIFT * k).astype(int)
        f = tex[dy:dy + 240, dx:dx + 320].copy()
        x1, y1, x2, y2 = _agent_box(k)
        f[y1:y2, x1:x2] = 255
        frames.append(f)
    return frames


def _cv_forecaster() -> LiveForecaster:
    return LiveForecaster(predictor=ConstantVelocity(12), memory=None, gsd_m=GSD, frame_step=2)


def _intruded(results, horizon: int = 10, start: int = 4) -> int:
    """Landings from frame `start` on whose footprint (1.5 m, no margin) the agent enters within `horizon` frames
    (judged with the true camera motion). A velocity needs two forecaster samples: the track starts at frame 1, the
    samples are the even frames, so the first forecast with a velocity is at frame 4."""
    r_px = LANDING["footprint_m"] / 2 / GSD
    hits = 0
    for t, res in enumerate(results):
        if res.site is None or t < start:
            continue
        c = res.to_frame_px(res.site.center_px)
        for j in range(t, min(len(results), t + horizon + 1)):
            cj = c - SHIFT * (j - t)  # a ground point moves against the camera
            x1, y1, x2, y2 = _agent_box(j)
            nearest = np.clip(cj, [x1, y1], [x2, y2])
            if np.hypot(*(cj - nearest)) < r_px:
                hits += 1
                break
    return hits


def test_video_safety_keeps_the_landing_clear_of_a_walking_agent_under_a_moving_camera():
    frames = _flight(30)
    runs = {}
    for name, forecaster in (("none", "none"), ("cv", _cv_forecaster())):
        vs = VideoSafety(GSD, FPS, detector=Detector(BlobRunner(), input_px=640), predictor=None,
                         forecaster=forecaster, landing=LANDING, static_every=5)
        runs[name] = [vs.update(f) for f in frames]
    # the chain runs: reliable ego-motion, one track, forecasts carried between the 2.5 fps samples
    cv = runs["cv"]
    assert sum(r.motion.reliable for r in cv) == len(frames) - 1
    assert {int(i) for r in cv for i in r.tracks.ids} == {1}
    later = cv[10]
    fc = later.forecasts
    assert fc.mean_px.shape == (1, 12, 2) and fc.mean_px[0, -1, 0] > fc.positions_px[0, 0] + 50  # ahead, to the right
    assert [r.static_refreshed for r in cv[:11]] == [k % 5 == 0 for k in range(11)]
    assert set(cv[1].timings_ms) == {"detect", "egomotion", "track", "forecast", "static", "dynamic", "sites"}
    # the static map alone lets the agent walk into the site; the forecast corridor does not
    assert _intruded(runs["none"]) >= 3
    assert _intruded(cv) == 0
    assert all(r.site is not None for r in cv)
    # hysteresis: the site moves with the ground (not with the image) while it is kept
    kept = [(a, b) for a, b in zip(cv[:-1], cv[1:]) if not b.switched]
    assert len(kept) >= 20
    for a, b in kept:
        np.testing.assert_allclose(b.to_frame_px(b.site.center_px), a.to_frame_px(a.site.center_px) - SHIFT, atol=1.5)


def test_video_safety_refuses_bad_frames():
    vs = VideoSafety(GSD, FPS, detector=Detector(BlobRunner(), input_px=640), predictor=None, forecaster="current")
    vs.update(np.zeros((64, 80, 3), np.uint8))
    with pytest.raises(SafelandError, match="frame 1 is 80x60 but earlier frames are 80x64"):
        vs.update(np.zeros((60, 80, 3), np.uint8))
    with pytest.raises(SafelandError, match="uint8 RGB"):
        vs.update(np.zeros((64, 80, 3), np.float32))
    with pytest.raises(SafelandError, match="gsd_m must be a positive number"):
        VideoSafety(0, FPS, detector=None, predictor=None)
    with pytest.raises(SafelandError, match="forecaster must be"):
        VideoSafety(GSD, FPS, detector=None, predictor=None, forecaster="kalman")


def _motion(k: int, H_ref: np.ndarray, reference: int = 0) -> CameraMotion:
    return CameraMotion(frame_index=k, H_prev_to_cur=np.eye(3), H_ref_to_cur=H_ref, reference_index=reference,
                        reliable=True)


def _shift(dx: float) -> np.ndarray:
    return np.array([[1, 0, dx], [0, 1, 0], [0, 0, 1.0]])


def test_static_map_is_carried_through_the_homography_and_smoothed_cautiously():
    carrier = StaticMapCarrier(every=3, smoothing=0.5)
    ranks = np.full((20, 40), 4, np.uint8)
    ranks[:, :10] = 1
    m0 = SafetyMap.from_ranks(ranks, confidence=np.ones(ranks.shape, np.float32))
    assert carrier.needs_refresh(_motion(0, np.eye(3)))
    carrier.refresh(m0, _motion(0, np.eye(3)), np.eye(3))
    assert not carrier.needs_refresh(_motion(2, _shift(5)))
    carried = carrier.carry(_motion(2, _shift(5)), _shift(5), (20, 40))
    assert (carried.ranks[:, 5:15] == 1).all() and (carried.ranks[:, 15:] == 4).all()
    assert (carried.ranks[:, :5] == 255).all() and (carried.score[:, :5] == 0).all()  # came into view: unknown
    assert carrier.needs_refresh(_motion(3, _shift(5)))  # every 3 frames
    assert carrier.needs_refresh(_motion(1, np.eye(3), reference=1))  # the reference was lost
    # a pixel that flickers to safe at one refresh stays at the lower rank; one that turns unsafe does so at once
    flicker = ranks.copy()
    flicker[:, :10] = 4
    flicker[:, 30:] = 0
    out = carrier.refresh(SafetyMap.from_ranks(flicker, confidence=np.ones(ranks.shape, np.float32)),
                          _motion(3, np.eye(3)), np.eye(3))
    assert (out.ranks[:, :10] == 3).all()  # (4 + 1) / 2 rounds to 3, below the new 4
    assert (out.ranks[:, 30:] == 0).all()
    np.testing.assert_allclose(out.score[:, :10], 0.5 * (1.0 + 0.25))
    raw = StaticMapCarrier(every=3, smoothing=0.0)
    raw.refresh(m0, _motion(0, np.eye(3)), np.eye(3))
    assert (raw.refresh(SafetyMap.from_ranks(flicker), _motion(3, np.eye(3)), np.eye(3)).ranks[:, :10] == 4).all()


def _map_with_patch(h: int, w: int, bright: tuple[int, int] | None) -> SafetyMap:
    """Ranks safe (3) everywhere with score 0.75, and optionally a very safe (score 1) patch around `bright`."""
    ranks = np.full((h, w), 3, np.uint8)
    score = np.full((h, w), 0.75, np.float32)
    if bright is not None:
        x, y = bright
        score[max(0, y - 15):y + 15, max(0, x - 15):x + 15] = 1.0
        ranks[max(0, y - 15):y + 15, max(0, x - 15):x + 15] = 4
    return SafetyMap(score=score, ranks=ranks, confidence=np.ones((h, w), np.float32))


def test_site_hysteresis_keeps_a_site_until_unsafe_or_clearly_beaten_for_long_enough():
    keeper = SiteKeeper(switch_margin=0.1, switch_frames=3)
    landing = dict(footprint_px=20, top_k=1)
    first = _map_with_patch(100, 160, (30, 50))
    d = keeper.update(select_sites(first, LandingSpec(**landing)), first, None)
    assert d.switched and d.event == "new" and d.site.center_px == pytest.approx((30, 50), abs=6)
    better = _map_with_patch(100, 160, (130, 50))  # now the best site is elsewhere, and scores 1.0 against 0.75
    for k in range(2):  # beaten for two frames: kept
        d = keeper.update(select_sites(better, LandingSpec(**landing)), better, np.eye(3))
        assert not d.switched and d.event == "kept" and d.site.center_px == pytest.approx((30, 50), abs=6)
    d = keeper.update(select_sites(better, LandingSpec(**landing)), better, np.eye(3))  # the third: switch
    assert d.switched and d.event == "better" and d.site.center_px == pytest.approx((130, 50), abs=6)
    assert keeper.switches == 2
    unsafe = _map_with_patch(100, 160, (30, 50))
    unsafe.ranks[30:70, 110:150] = 0  # the kept site turns unsafe: leave it at once
    d = keeper.update(select_sites(unsafe, LandingSpec(**landing)), unsafe, np.eye(3))
    assert d.switched and d.event == "unacceptable" and not (110 <= d.site.center_px[0] <= 150)
    blocked = SafetyMap.from_ranks(np.zeros((100, 160), np.uint8))
    d = keeper.update(select_sites(blocked, LandingSpec(**landing)), blocked, np.eye(3))
    assert d.site is None and d.event == "refused" and "no landable pixel" in d.refusal and "16000" in d.refusal
    # without hysteresis the best site of each frame is taken at once
    plain = SiteKeeper(hysteresis=False)
    plain.update(select_sites(first, LandingSpec(**landing)), first, None)
    assert plain.update(select_sites(better, LandingSpec(**landing)), better, np.eye(3)).switched


def _write_video(path: Path, frames, fps: float = FPS) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (frames[0].shape[1], frames[0].shape[0]))
    for f in frames:
        w.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    w.release()
    return path


def test_video_command_writes_valid_outputs(tmp_path, monkeypatch):
    jsonschema = pytest.importorskip("jsonschema")
    from safeland.dynamic.track import read_mot

    video = _write_video(tmp_path / "flight.mp4", _flight(8))
    # the stand-in detector (the shipped one is not trained yet): it finds the walking agent
    monkeypatch.setattr(Detector, "load", classmethod(lambda cls, *a, **k: Detector(BlobRunner(), input_px=640)))
    out = tmp_path / "out"
    args = ["video", str(video), "--out", str(out), "--gsd-m", str(GSD), "--model", "none",
            "--footprint-m", "1.5", "--no-progress", "--static-every", "4"]
    assert cli(args) == 0
    schema = json.loads((Path(__file__).resolve().parents[1] / "safeland/schemas/video-frames-v1.json").read_text())
    lines = (out / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 8
    for line in lines:
        jsonschema.validate(json.loads(line), schema)
    rec = json.loads(lines[5])
    assert rec["frame"] == 5 and rec["t_s"] == pytest.approx(1.0) and rec["site"]["radius_px"] == pytest.approx(25)
    assert [json.loads(x)["static_refreshed"] for x in lines] == [k % 4 == 0 for k in range(8)]
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 8 and cap.read()[1].shape == (240, 320, 3)
    cap.release()
    tracks = read_mot(out / "tracks.txt", kind="res")
    assert len(tracks) and sum(len(json.loads(x)["tracks"]) for x in lines) == len(tracks)
    assert "8 frames" in (out / "report.md").read_text() and (out / "report.png").stat().st_size > 1000
    assert cli(args) == 2  # outputs exist: refused without --overwrite
    bad = json.loads(lines[0])
    del bad["timings_ms"]
    with pytest.raises(jsonschema.ValidationError):  # the schema can fail: a record without its timings
        jsonschema.validate(bad, schema)


def test_video_command_bad_input_writes_nothing(tmp_path, capsys):
    from PIL import Image

    det = tiny_detector_checkpoint(tmp_path / "det.pt")
    common = ["--gsd-m", str(GSD), "--detector", str(det), "--model", "none", "--forecaster", "current",
              "--no-progress", "--footprint-m", "1.5"]
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all")
    assert cli(["video", str(tmp_path / "junk.mp4"), "--out", str(tmp_path / "o1"), *common]) == 2
    err = capsys.readouterr().err.strip()
    assert "junk.mp4" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o1").exists()
    assert cli(["video", str(tmp_path / "missing.mp4"), "--out", str(tmp_path / "o1"), *common]) == 2
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, f in enumerate(_flight(3)):
        Image.fromarray(f).save(folder / f"{k + 1:06d}.png")
    assert cli(["video", str(folder), "--out", str(tmp_path / "o2"), *common]) == 2  # no --fps for a folder
    assert "--fps" in capsys.readouterr().err
    Image.fromarray(_flight(4)[3][:200]).save(folder / "000004.png")
    assert cli(["video", str(folder), "--out", str(tmp_path / "o2"), "--fps", "5", *common]) == 2
    err = capsys.readouterr().err  # a frame of another size: named before any output (issue 32)
    assert "frame 000004.png is 320x200 px but the frames before it are 320x240" in err
    assert not (tmp_path / "o2").exists()


def test_video_command_sends_the_site_of_every_frame_over_mavlink(tmp_path, monkeypatch):
    pytest.importorskip("pymavlink")
    from test_mavlink import _receiver

    video = _write_video(tmp_path / "flight.mp4", _flight(3))
    monkeypatch.setattr(Detector, "load", classmethod(lambda cls, *a, **k: Detector(BlobRunner(), input_px=640)))
    rx, port = _receiver()
    try:
        assert cli(["video", str(video), "--out", str(tmp_path / "o"), "--altitude-m", "10", "--fov-deg", "90",
                    "--model", "none", "--forecaster", "current", "--footprint-m", "1.5", "--no-progress",
                    "--mavlink", f"udpout:127.0.0.1:{port}"]) == 0
        msgs = [rx.recv_match(type="LANDING_TARGET", blocking=True, timeout=5) for _ in range(3)]
    finally:
        rx.close()
    recs = [json.loads(x) for x in (tmp_path / "o" / "frames.jsonl").read_text().splitlines()]
    assert all(m is not None for m in msgs) and all(r["mavlink"]["sent"] for r in recs)
    for m, r in zip(msgs, recs):
        assert m.angle_x == pytest.approx(r["mavlink"]["landing_target"]["angle_x"], abs=1e-6)
        # the angle of the site's frame pixel seen by the 90-degree camera (fx = 160 px on 320 px)
        x, y = r["site"]["center_px"]
        assert abs(m.angle_x) == pytest.approx(abs(np.arctan((x + 0.5 - 160) / 160)), abs=0.02)


def test_video_command_ends_cleanly_on_ctrl_c(tmp_path, monkeypatch, capsys):
    video = _write_video(tmp_path / "flight.mp4", _flight(6))
    monkeypatch.setattr(Detector, "load", classmethod(lambda cls, *a, **k: Detector(BlobRunner(), input_px=640)))
    original = VideoSafety.update

    def update(self, rgb, *a, **k):  # the user presses Ctrl-C during the fourth frame
        if self.index == 2:
            raise KeyboardInterrupt
        return original(self, rgb, *a, **k)

    monkeypatch.setattr(VideoSafety, "update", update)
    out = tmp_path / "o"
    assert cli(["video", str(video), "--out", str(out), "--gsd-m", str(GSD), "--model", "none", "--forecaster",
                "current", "--footprint-m", "1.5", "--no-progress"]) == 130  # a file: interrupted (issue 32)
    assert "(interrupted)" in capsys.readouterr().out
    assert len((out / "frames.jsonl").read_text().splitlines()) == 3
    assert "interrupted before the end" in (out / "report.md").read_text()
    cap = cv2.VideoCapture(str(out / "video.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
    cap.release()


def test_a_detection_the_tracker_has_not_confirmed_is_drawn_where_it_stands():
    frame = _flight(1)[0]
    vs = VideoSafety(GSD, FPS, detector=Detector(BlobRunner(), input_px=640), predictor=None, forecaster="current",
                     landing=LANDING)
    res = vs.update(frame)  # first frame: the tracker has confirmed nothing yet
    assert len(res.detections) == 1 and len(res.tracks) == 0
    x1, y1, x2, y2 = _agent_box(0)
    assert res.map.ranks[(y1 + y2) // 2, (x1 + x2) // 2] == 0
    np.testing.assert_allclose(res.forecasts.untracked_px, [[(x1 + x2) / 2, (y1 + y2) / 2]], atol=1)


class _CountingBlobRunner(BlobRunner):
    """The stand-in detector network, counting its calls."""

    calls = 0

    def __call__(self, image):
        self.calls += 1
        return super().__call__(image)


def test_detect_every_runs_the_detector_on_every_nth_frame_and_carries_the_track_between():
    frames = _flight(24)
    runs = {}
    for n in (1, 3):
        runner = _CountingBlobRunner()
        vs = VideoSafety(GSD, FPS, detector=Detector(runner, input_px=640), predictor=None, forecaster="current",
                         landing=LANDING, detect_every=n)
        runs[n] = ([vs.update(f) for f in frames], runner.calls)
    every, _ = runs[1]
    res, calls = runs[3]
    assert [r.detected for r in res] == [k % 3 == 0 for k in range(24)] and calls == 8
    assert all(r.detected for r in every)
    # one track throughout, with the same id as when every frame is detected
    assert {int(i) for r in res for i in r.tracks.ids} == {int(i) for r in every for i in r.tracks.ids} == {1}
    # between detections the agent is carried with the camera and its own velocity: where it really is (the camera
    # alone would leave it 3 px per frame behind: it walks 3 px per frame right across the image)
    carried = [(k, r) for k, r in enumerate(res) if not r.detected and len(r.tracks) and k > 6]
    assert len(carried) >= 8
    for k, r in carried:
        np.testing.assert_allclose(r.tracks.boxes_xyxy[0], _agent_box(k), atol=1.5)
        assert len(r.detections) == 1  # carried, not detected: `calls == 8` above counts the detector's runs
    # ... so the map keeps the agent's disc where it is
    k, r = carried[-1]
    x1, y1, x2, y2 = _agent_box(k)
    g = r.map_scale
    assert r.map.ranks[int((y1 + y2) / 2 * g), int((x1 + x2) / 2 * g)] == 0


def test_detect_every_still_detects_forecaster_samples_and_frames_with_unreliable_motion():
    frames = _flight(12)
    frames[5] = np.zeros_like(frames[5])  # a blank frame: no camera motion can be estimated into it
    vs = VideoSafety(GSD, FPS, detector=Detector(_CountingBlobRunner(), input_px=640), predictor=None,
                     forecaster=_cv_forecaster(), landing=LANDING, detect_every=4)
    res = [vs.update(f) for f in frames]
    assert not res[5].motion.reliable and res[5].detected
    # the forecaster samples every 2nd frame (2.5 of 5 fps): those are all detected, and the odd frames carried
    # unless the motion into them (or out of the blank frame) is unreliable
    for k, r in enumerate(res):
        assert r.detected == (k % 2 == 0 or not r.motion.reliable), k
    with pytest.raises(SafelandError, match="detect_every must be an integer >= 1"):
        VideoSafety(GSD, FPS, detector=None, predictor=None, detect_every=0)


def test_video_command_detect_every_records_which_frames_were_detected(tmp_path, monkeypatch):
    jsonschema = pytest.importorskip("jsonschema")
    video = _write_video(tmp_path / "flight.mp4", _flight(6))
    monkeypatch.setattr(Detector, "load", classmethod(lambda cls, *a, **k: Detector(BlobRunner(), input_px=640)))
    out = tmp_path / "out"
    assert cli(["video", str(video), "--out", str(out), "--gsd-m", str(GSD), "--model", "none", "--forecaster",
                "current", "--footprint-m", "1.5", "--no-progress", "--detect-every", "2"]) == 0
    schema = json.loads((Path(__file__).resolve().parents[1] / "safeland/schemas/video-frames-v1.json").read_text())
    records = [json.loads(x) for x in (out / "frames.jsonl").read_text().splitlines()]
    for rec in records:
        jsonschema.validate(rec, schema)
    assert [r["detected"] for r in records] == [True, False] * 3
    assert "the detector ran on 3 of the frames" in (out / "report.md").read_text()
    assert cli(["video", str(video), "--out", str(tmp_path / "o2"), "--gsd-m", str(GSD), "--detect-every", "0"]) == 2  # argparse refuses it: nothing written
    assert not (tmp_path / "o2").exists()


def test_detect_every_auto_keeps_at_least_12_5_detections_a_second():
    from safeland.dynamic.video import auto_detect_every

    assert [auto_detect_every(f) for f in (5, 12.5, 24, 25, 29.97, 30, 50, 60)] == [1, 1, 1, 2, 2, 2, 4, 4]
    assert VideoSafety(GSD, 25.0, detector=None, predictor=None).detect_every == 2
    assert VideoSafety(GSD, FPS, detector=None, predictor=None).detect_every == 1
    assert VideoSafety(GSD, 25.0, detector=None, predictor=None, detect_every=1).detect_every == 1


class _FaintBlobRunner(BlobRunner):
    """The stand-in detector with the shipped CenterNet's score range: peaks of 0.45 (the trackers' own start
    threshold is 0.7)."""

    def __call__(self, image):
        peaks, size, offset = super().__call__(image)
        return peaks * 0.5, size, offset


@pytest.mark.parametrize("tracker", ["bytetrack", "sort", "ocsort"])  # botsort: see safeland.dynamic.track.registry
def test_agents_with_the_detectors_scores_are_tracked(tracker):
    from safeland.dynamic.track.registry import detector_thresholds

    assert set(detector_thresholds(tracker, 0.3).values()) == {0.3}
    vs = VideoSafety(GSD, FPS, detector=Detector(_FaintBlobRunner(), input_px=640, conf=0.3), predictor=None,
                     forecaster="current", tracker=tracker, landing=LANDING)
    res = [vs.update(f) for f in _flight(8)]
    assert all(len(r.detections) == 1 and r.detections.confidence[0] < 0.5 for r in res)
    assert {int(i) for r in res[3:] for i in r.tracks.ids} == {1}  # confirmed after a few frames, one id
