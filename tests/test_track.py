"""Tests for safeland.dynamic.track: CMC through a crossing, MOT I/O, evaluator vs published scores, HOTA hand cases, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.dynamic.track import (
    TRACKERS,
    MotData,
    MultiObjectTracker,
    create_tracker,
    evaluate_mot,
    evaluate_mot_files,
    read_mot,
    run_tracker_on_mot,
    warp_tracklets,
    write_mot,
)

# --------------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------------


def _similarity_h(theta_deg: float, tx: float, ty: float, s: float = 1.0, centre=(320.0, 240.0)) -> np.ndarray:
    """Rotation by theta and scale s about `centre`, then a shift (tx, ty): 3x3 float64."""
    t = np.radians(theta_deg)
    r = np.array([[s * np.cos(t), -s * np.sin(t), 0], [s * np.sin(t), s * np.cos(t), 0], [0, 0, 1.0]])
    c = np.array([[1, 0, centre[0]], [0, 1, centre[1]], [0, 0, 1.0]])
    sh = np.array([[1, 0, tx], [0, 1, ty], [0, 0, 1.0]])
    return sh @ c @ r @ np.linalg.inv(c)


def _crossing_scene(n_frames: int = 40, seed: int = 0):
    """Two 40x80 px walkers crossing on the ground while the camera shakes.

    Walker A moves right and B moves left at 6 px/frame in ground (frame-0) coordinates, 8 px apart
    vertically, so their boxes overlap heavily around frame 20. Each frame the camera applies a known
    homography (rotation up to 3 deg, shift up to 30 px, scale +-2 %) to the previous view.

    Returns:
        boxes: list of (2, 4) xyxy detections per frame (row 0 = A, row 1 = B), 0.5 px noise.
        homs: list of (3, 3) previous->current homographies (None for frame 0).
        gt: MotData ground truth (ids 1 = A, 2 = B).
    """
    rng = np.random.default_rng(seed)
    a0, b0, v = np.array([200.0, 236.0]), np.array([440.0, 244.0]), np.array([6.0, 0.0])
    m = np.eye(3)
    boxes, homs = [], []
    for t in range(n_frames):
        if t:
            h = _similarity_h(3 * np.sin(0.7 * t), 30 * np.sin(1.3 * t), 20 * np.cos(1.1 * t), 1 + 0.02 * np.sin(0.5 * t))
            m = h @ m
            homs.append(h)
        else:
            homs.append(None)
        frame_boxes = []
        for c in (a0 + v * t, b0 - v * t):
            p = m @ np.array([c[0], c[1], 1.0])
            p = p[:2] / p[2]
            frame_boxes.append([p[0] - 20, p[1] - 40, p[0] + 20, p[1] + 40])
        boxes.append(np.asarray(frame_boxes) + rng.normal(0, 0.5, (2, 4)))
    f = np.repeat(np.arange(1, n_frames + 1), 2)
    ids = np.tile([1, 2], n_frames)
    xyxy = np.concatenate(boxes)
    xywh = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
    gt = MotData(f, ids, xywh, np.ones(len(f)), np.full(len(f), -1), np.full(len(f), -1.0))
    return boxes, homs, gt


def _ids_per_object(tracker: str, use_cmc: bool) -> dict[int, set[int]]:
    boxes, homs, _ = _crossing_scene()
    mot = MultiObjectTracker(tracker, minimum_consecutive_frames=1)
    seen: dict[int, set[int]] = {0: set(), 1: set()}
    for b, h in zip(boxes, homs):
        t = mot.update(b, np.full(2, 0.9), homography=h if use_cmc else None)
        for i, d in zip(t.ids, t.det_index):
            seen[int(d)].add(int(i))
    if use_cmc:
        assert mot.frames_compensated == len(boxes) - 1  # the hook ran on every frame after the first
    return seen


def _mot(rows) -> MotData:
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    n = len(a)
    return MotData(a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2:6], np.ones(n),
                   np.full(n, -1), np.full(n, -1.0))


# --------------------------------------------------------------------------------------------------
# registry and camera-motion compensation
# --------------------------------------------------------------------------------------------------


def test_registry_builds_every_tracker_and_rejects_unknown():
    from trackers.core.base import BaseTracker

    assert set(TRACKERS) == {"sort", "bytetrack", "ocsort", "botsort"}
    for name in TRACKERS:
        assert isinstance(create_tracker(name), BaseTracker)
    assert create_tracker("botsort").enable_cmc is False  # ego-motion comes from outside
    with pytest.raises(SafelandError, match="unknown"):
        create_tracker("deepsort")
    with pytest.raises(SafelandError, match="does not accept"):
        create_tracker("sort", no_such_option=1)


@pytest.mark.parametrize("tracker", sorted(TRACKERS))
def test_ids_survive_crossing_under_camera_motion_only_with_cmc(tracker):
    with_cmc = _ids_per_object(tracker, use_cmc=True)
    assert len(with_cmc[0]) == 1 and len(with_cmc[1]) == 1, with_cmc
    assert with_cmc[0] != with_cmc[1]
    without = _ids_per_object(tracker, use_cmc=False)
    # Same detections, no compensation: the shaking camera breaks the tracks into many ids.
    assert len(without[0]) + len(without[1]) > 4, without


@pytest.mark.parametrize("tracker", sorted(TRACKERS))
def test_cmc_keeps_an_agent_the_camera_follows(tracker):
    """The ground races past at 40 px per frame. A car parked on it moves with the ground; a motorbike the drone
    follows stays in the middle of the image. With CMC both keep one id (the follow hypothesis of an
    unproven track: `follow_unproven_tracklets`); the bike used to get no confirmed track at all."""
    mot = MultiObjectTracker(tracker, frame_rate=5, minimum_consecutive_frames=2)
    shift = np.array([[1, 0, 0], [0, 1, 40.0], [0, 0, 1]])
    ids = {"car": set(), "bike": set()}
    for t in range(12):
        car = np.array([100, 20 + 40 * t, 130, 50 + 40 * t], float)
        bike = np.array([300, 200 + 1.5 * t, 330, 230 + 1.5 * t], float)  # nearly still in the image
        tracks = mot.update(np.stack([car, bike]), np.ones(2), homography=shift if t else None)
        for tid, det in zip(tracks.ids, tracks.det_index):
            ids["car" if det == 0 else "bike"].add(int(tid))
    assert len(ids["car"]) == 1 and len(ids["bike"]) == 1, ids
    assert mot.followed >= 1


def test_crossing_scores_with_and_without_cmc():
    boxes, homs, gt = _crossing_scene()
    dets = _mot([[f + 1, -1, *b[:2], *(b[2:] - b[:2])] for f, fb in enumerate(boxes) for b in fb])
    with_cmc = run_tracker_on_mot(dets, "sort", homographies={f + 1: h for f, h in enumerate(homs) if h is not None},
                                  minimum_consecutive_frames=1)
    without = run_tracker_on_mot(dets, "sort", minimum_consecutive_frames=1)
    m1, m0 = evaluate_mot(gt, with_cmc), evaluate_mot(gt, without)
    # SORT confirms a track on its second matched frame, so only frame 1's two boxes are missed.
    assert m1["IDSW"] == 0 and m1["FP"] == 0 and m1["FN"] == 2 and m1["IDF1"] > 0.98
    assert m0["IDF1"] < 0.6 and m0["MOTA"] < m1["MOTA"]


def test_warp_states_hand_computed():
    """Translation moves positions only; a 2x zoom about the origin doubles sizes and velocities."""
    from trackers.core.ocsort.tracklet import OCSORTTracklet
    from trackers.core.sort.tracklet import SORTTracklet
    from trackers.utils.state_representations import XCYCSRStateEstimator, XCYCWHStateEstimator

    box = np.array([10.0, 20.0, 30.0, 60.0])  # centre (20, 40), 20 x 40
    t = SORTTracklet(box)  # XYXY state
    t.state_estimator.kf.state[4:, 0] = [1.0, 2.0, 1.0, 2.0]
    shift = np.array([[1, 0, 5.0], [0, 1, -3.0], [0, 0, 1]])
    warp_tracklets(shift, [t])
    np.testing.assert_allclose(t.state_estimator.kf.state[:, 0], [15, 17, 35, 57, 1, 2, 1, 2], atol=1e-9)

    zoom = np.diag([2.0, 2.0, 1.0])
    t = SORTTracklet(box)
    t.state_estimator.kf.state[4:, 0] = [1.0, 2.0, 1.0, 2.0]
    p0 = t.state_estimator.kf.state_covariance.copy()
    warp_tracklets(zoom, [t])
    np.testing.assert_allclose(t.state_estimator.kf.state[:, 0], [20, 40, 60, 120, 2, 4, 2, 4], atol=1e-9)
    np.testing.assert_allclose(t.state_estimator.kf.state_covariance, 4 * p0, atol=1e-9)

    t = SORTTracklet(box, state_estimator_class=XCYCWHStateEstimator)
    warp_tracklets(zoom, [t])
    np.testing.assert_allclose(t.state_estimator.kf.state[:4, 0], [40, 80, 40, 80], atol=1e-9)

    # XCYCSR (x, y, area, w/h): area x4, aspect ratio unchanged; OC-SORT's last observation follows.
    t = OCSORTTracklet(box, state_estimator_class=XCYCSRStateEstimator)
    warp_tracklets(zoom, [t])
    np.testing.assert_allclose(t.state_estimator.kf.state[:4, 0], [40, 80, 4 * 800, 0.5], atol=1e-9)
    np.testing.assert_allclose(t.last_observation, [20, 40, 60, 120], atol=1e-9)

    # 90 degree rotation about the box centre: width and height keep their image axes (first-order model).
    rot = _similarity_h(90, 0, 0, centre=(20.0, 40.0))
    t = SORTTracklet(box)
    warp_tracklets(rot, [t])
    np.testing.assert_allclose(t.state_estimator.kf.state[:4, 0], box, atol=1e-9)


def test_update_validates_inputs():
    mot = MultiObjectTracker("sort")
    with pytest.raises(SafelandError, match="3x3"):
        mot.update(np.zeros((1, 4)) + [0, 0, 10, 10], homography=np.eye(2))
    with pytest.raises(SafelandError, match="singular"):
        mot.update(np.zeros((1, 4)) + [0, 0, 10, 10], homography=np.zeros((3, 3)))
    with pytest.raises(SafelandError, match="scores"):
        mot.update(np.zeros((2, 4)) + [0, 0, 10, 10], scores=np.ones(3))
    with pytest.raises(SafelandError, match="x2 >= x1"):
        mot.update(np.array([[10.0, 0, 0, 10]]))
    assert len(mot.update(np.zeros((0, 4)))) == 0  # an empty frame is fine


def test_state_box_source_returns_kalman_boxes():
    mot = MultiObjectTracker("sort", box_source="state", minimum_consecutive_frames=1)
    for k in range(3):
        t = mot.update(np.array([[10.0 + k, 10, 30 + k, 50]]), np.ones(1))
    assert len(t) == 1 and t.ids[0] == 1
    assert np.all(np.isfinite(t.boxes_xyxy)) and abs(t.boxes_xyxy[0, 0] - 12.0) < 1.0


# --------------------------------------------------------------------------------------------------
# MOTChallenge I/O
# --------------------------------------------------------------------------------------------------


def test_mot_round_trip(tmp_path):
    frame = np.array([2, 1, 1, 3])
    ids = np.array([5, 2, 1, 5])
    boxes = np.array([[1.5, 2.25, 10, 20], [0, 0, 5, 5], [100.125, 50, 30, 60], [3, 4, 10, 20]])
    conf = np.array([0.9, 0.8, 0.7, 0.6])
    p = write_mot(tmp_path / "res.txt", frame, ids, boxes, conf)
    back = read_mot(p)
    order = np.lexsort((ids, frame))
    np.testing.assert_array_equal(back.frame, frame[order])
    np.testing.assert_array_equal(back.ids, ids[order])
    np.testing.assert_allclose(back.boxes_xywh, boxes[order], atol=1e-3)
    np.testing.assert_allclose(back.conf, conf[order], atol=1e-4)
    np.testing.assert_allclose(back.boxes_xyxy[0], [100.125, 50, 130.125, 110], atol=1e-3)
    assert list(back.rows(1)) == [0, 1] and len(back.rows(7)) == 0
    assert not list(tmp_path.glob(".res.txt.*"))  # atomic write leaves no temporary file


def test_read_mot_bad_inputs(tmp_path):
    empty = tmp_path / "det.txt"
    empty.write_text("")
    with pytest.raises(SafelandError, match="no data lines"):
        read_mot(empty, kind="det")
    blank = tmp_path / "blank.txt"
    blank.write_text("\n  \n# comment\n")
    with pytest.raises(SafelandError, match="no data lines"):
        read_mot(blank, kind="det")
    bad = tmp_path / "bad.txt"
    bad.write_text("1,-1,1,2,3,4,0.9\n2,-1,1,2,3\n")
    with pytest.raises(SafelandError, match=r"bad\.txt:2: expected at least 6"):
        read_mot(bad)
    bad.write_text("1,-1,1,2,3,4,0.9\n\n3,-1,1,abc,3,4,0.9\n")
    with pytest.raises(SafelandError, match=r"bad\.txt:3: non-numeric"):
        read_mot(bad)
    bad.write_text("0,-1,1,2,3,4,0.9\n")
    with pytest.raises(SafelandError, match=r"bad\.txt:1: frame number"):
        read_mot(bad)
    bad.write_text("1,-1,1,2,-3,4,0.9\n")
    with pytest.raises(SafelandError, match=r"bad\.txt:1: negative box"):
        read_mot(bad)
    with pytest.raises(SafelandError, match="no such"):
        read_mot(tmp_path / "missing.txt")
    dets = tmp_path / "dets.txt"
    dets.write_text("1,-1,1,2,3,4,0.9\n2,-1,1,2,3,4,0.8\n")
    assert len(read_mot(dets, kind="det")) == 2
    for kind in ("gt", "res"):  # a detection file given as tracks
        with pytest.raises(SafelandError, match="detection file"):
            read_mot(dets, kind=kind)


def test_gt_formats(tmp_path):
    mot16 = tmp_path / "gt16.txt"
    mot16.write_text("1,1,0,0,10,10,1,1,1.0\n1,2,50,50,10,10,1,7,0.5\n")
    g = read_mot(mot16, kind="gt")
    assert list(g.classes) == [1, 7] and g.visibility[1] == 0.5
    mot15 = tmp_path / "gt15.txt"
    mot15.write_text("1,1,0,0,10,10,1,4.5,5.5,0\n")
    assert list(read_mot(mot15, kind="gt").classes) == [-1]  # columns 8-10 are world x, y, z


def test_mot16_distractors_and_classes_are_handled_like_trackeval(tmp_path):
    # gt: pedestrian 1, static person (class 7, distractor), car (class 3, not scored)
    gt = tmp_path / "gt.txt"
    gt.write_text("1,1,0,0,10,20,1,1,1\n1,2,100,0,10,20,1,7,1\n1,3,200,0,40,20,1,3,1\n")
    res = tmp_path / "res.txt"
    res.write_text("1,1,0,0,10,20,1,-1,-1,-1\n1,2,100,0,10,20,1,-1,-1,-1\n1,3,200,0,40,20,1,-1,-1,-1\n")
    m = evaluate_mot_files(gt, res)
    # the box on the distractor is removed; the one on the car is a false positive
    assert (m["TP"], m["FP"], m["FN"], m["num_gt_dets"]) == (1, 1, 0, 1)


# --------------------------------------------------------------------------------------------------
# evaluation: hand cases
# --------------------------------------------------------------------------------------------------


def test_perfect_tracking_scores_one():
    gt = _mot([[f, i, 10 * i + f, 5, 8, 16] for f in range(1, 11) for i in (1, 2, 3)])
    res = _mot([[f, 10 + i, 10 * i + f, 5, 8, 16] for f in range(1, 11) for i in (1, 2, 3)])
    m = evaluate_mot(gt, res)
    for k in ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "recall", "precision"):
        assert m[k] == pytest.approx(1.0), k
    assert (m["FP"], m["FN"], m["IDSW"]) == (0, 0, 0)


def test_hota_id_switch_halfway_is_sqrt_half():
    # One object, 10 frames, perfectly located; the tracker changes id after frame 5.
    # DetA = 1; each TP's association has TPA = 5, FNA = 5, FPA = 0 -> AssA = 0.5 -> HOTA = sqrt(0.5).
    gt = _mot([[f, 1, 0, 0, 10, 10] for f in range(1, 11)])
    res = _mot([[f, 1 if f <= 5 else 2, 0, 0, 10, 10] for f in range(1, 11)])
    m = evaluate_mot(gt, res)
    assert m["DetA"] == pytest.approx(1.0)
    assert m["AssA"] == pytest.approx(0.5)
    assert m["HOTA"] == pytest.approx(np.sqrt(0.5))
    assert m["IDSW"] == 1 and m["MOTA"] == pytest.approx(0.9) and m["IDF1"] == pytest.approx(0.5)


def test_hota_half_detected_is_half():
    # 4 gt boxes, 2 found with one id: DetA = 2 / 4; AssA: TPA = 2, FNA = 2 -> 0.5; HOTA = 0.5.
    gt = _mot([[f, 1, 0, 0, 10, 10] for f in range(1, 5)])
    res = _mot([[f, 7, 0, 0, 10, 10] for f in (1, 2)])
    m = evaluate_mot(gt, res)
    assert m["DetA"] == pytest.approx(0.5) and m["AssA"] == pytest.approx(0.5) and m["HOTA"] == pytest.approx(0.5)
    assert m["MOTA"] == pytest.approx(0.5) and m["FN"] == 2


def test_hota_localisation_thresholds():
    # IoU = 0.625 everywhere (10x10 box vs 10x16 box covering it... 100 / 160): counted for the 12 alphas
    # 0.05..0.60, missed for the 7 alphas 0.65..0.95 -> HOTA = 12 / 19.
    gt = _mot([[f, 1, 0, 0, 10, 10] for f in range(1, 6)])
    res = _mot([[f, 1, 0, 0, 10, 16] for f in range(1, 6)])
    m = evaluate_mot(gt, res)
    assert m["HOTA"] == pytest.approx(12 / 19)
    assert m["MOTA"] == pytest.approx(1.0)  # above the 0.5 CLEAR threshold
    assert evaluate_mot(gt, res, iou_threshold=0.7)["MOTA"] == pytest.approx(-1.0)  # 5 FN + 5 FP over 5 gt


def test_empty_result_and_duplicate_ids(tmp_path):
    gt = _mot([[f, 1, 0, 0, 10, 10] for f in range(1, 4)])
    empty = MotData(*(np.zeros(0, dtype=np.int64),) * 2, np.zeros((0, 4)), np.zeros(0),
                    np.zeros(0, dtype=np.int64), np.zeros(0))
    m = evaluate_mot(gt, empty)
    assert m["HOTA"] == 0.0 and m["FN"] == 3 and m["MOTA"] == 0.0
    dup = _mot([[1, 4, 0, 0, 10, 10], [1, 4, 50, 0, 10, 10]])
    with pytest.raises(SafelandError, match="appears twice in frame 1"):
        evaluate_mot(gt, dup)


# --------------------------------------------------------------------------------------------------
# evaluation: real data (published scores; cross-checks with motmetrics and TrackEval)
# --------------------------------------------------------------------------------------------------

PUBLISHED_REFERENCE = {"TUD-Campus": (52.6, 55.8), "TUD-Stadtmitte": (56.4, 64.5)}  # MOTA, IDF1 (data README)


@pytest.fixture(scope="module")
def tud(shared_data):
    root = shared_data / "tracking" / "mot15_tud"
    if not root.is_dir():
        pytest.skip(f"{root} not found")
    return root


@pytest.mark.parametrize("seq", sorted(PUBLISHED_REFERENCE))
def test_evaluator_reproduces_published_reference_scores(tud, seq):
    m = evaluate_mot_files(tud / seq / "gt" / "gt.txt", tud / seq / "pymotmetrics_reference_tracker.txt")
    mota, idf1 = PUBLISHED_REFERENCE[seq]
    assert round(100 * m["MOTA"], 1) == mota
    assert round(100 * m["IDF1"], 1) == idf1


@pytest.mark.parametrize("seq", sorted(PUBLISHED_REFERENCE))
def test_evaluator_matches_motmetrics(tud, seq):
    mm = pytest.importorskip("motmetrics")
    from safeland.dynamic.track.trackers_adapter import box_iou as _box_iou

    gt = read_mot(tud / seq / "gt" / "gt.txt", kind="gt")
    res = read_mot(tud / seq / "pymotmetrics_reference_tracker.txt")
    acc = mm.MOTAccumulator(auto_id=True)
    for f in range(1, int(max(gt.frame.max(), res.frame.max())) + 1):
        gi, ri = gt.rows(f), res.rows(f)
        iou = _box_iou(gt.boxes_xywh[gi], res.boxes_xywh[ri], "xywh")
        dist = 1 - iou
        dist[iou < 0.5] = np.nan  # motmetrics: NaN = may not match
        acc.update(gt.ids[gi].tolist(), res.ids[ri].tolist(), dist)
    s = mm.metrics.create().compute(acc, metrics=["mota", "idf1", "num_switches", "num_false_positives",
                                                  "num_misses"], name="x").iloc[0]
    m = evaluate_mot(gt, res)
    assert abs(m["MOTA"] - s["mota"]) < 1e-3 and abs(m["IDF1"] - s["idf1"]) < 1e-3
    assert (m["IDSW"], m["FP"], m["FN"]) == (s["num_switches"], s["num_false_positives"], s["num_misses"])


def test_hota_matches_trackeval(tud):
    trackeval = pytest.importorskip("trackeval")
    from safeland.dynamic.track.evaluate import prepare as _prepare

    for seq in sorted(PUBLISHED_REFERENCE):
        gt = read_mot(tud / seq / "gt" / "gt.txt", kind="gt")
        res = read_mot(tud / seq / "pymotmetrics_reference_tracker.txt")
        data = _prepare(gt, res, None)
        ref = trackeval.metrics.HOTA().eval_sequence(data)
        m = evaluate_mot(gt, res)
        for k in ("HOTA", "DetA", "AssA", "LocA"):
            assert abs(m[k] - float(np.mean(ref[k]))) < 1e-3, (seq, k)


def test_trackers_on_tud_campus_reach_the_goal(tud):
    """BoT-SORT with the package defaults (IoU association, no CMC: static camera) on SORT's detections."""
    dets = read_mot(tud / "sort_frcnn_dets" / "TUD-Campus" / "det" / "det.txt", kind="det")
    gt = read_mot(tud / "TUD-Campus" / "gt" / "gt.txt", kind="gt")
    m = evaluate_mot(gt, run_tracker_on_mot(dets, "botsort"))
    assert m["MOTA"] >= 0.627  # published SORT with the same detections: 62.7
    for name in ("sort", "bytetrack", "ocsort"):  # the others track too (sanity floor, far above no tracking)
        assert evaluate_mot(gt, run_tracker_on_mot(dets, name))["MOTA"] > 0.5, name


# --------------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------------


def test_cli_track_and_eval_round_trip(tmp_path, capsys):
    boxes, _, gt = _crossing_scene(n_frames=12)
    det = tmp_path / "det.txt"
    det.write_text("".join(f"{f + 1},-1,{b[0]:.3f},{b[1]:.3f},{b[2] - b[0]:.3f},{b[3] - b[1]:.3f},0.9,-1,-1,-1\n"
                           for f, fb in enumerate(boxes) for b in fb))
    gt_path = write_mot(tmp_path / "gt.txt", gt.frame, gt.ids, gt.boxes_xywh)
    out = tmp_path / "res.txt"
    assert main(["track", "--dets", str(det), "--out", str(out), "--tracker", "sort", "--no-progress",
                 "--min-hits", "1"]) == 0
    assert read_mot(out).frame.max() >= 10
    js = tmp_path / "m.json"
    assert main(["track-eval", "--gt", str(gt_path), "--res", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert "HOTA" in printed and "MOTA" in printed
    data = json.loads(js.read_text())
    assert {"HOTA", "MOTA", "IDF1", "recall", "precision", "FP", "FN", "IDSW"} <= set(data)
    assert 0.0 < data["HOTA"] <= 1.0


def test_cli_errors_exit_2_without_traceback(tmp_path, capsys):
    empty = tmp_path / "det.txt"
    empty.write_text("")
    assert main(["track", "--dets", str(empty), "--out", str(tmp_path / "r.txt")]) == 2
    assert "no data lines" in capsys.readouterr().err
    bad = tmp_path / "bad.txt"
    bad.write_text("1,-1,0,0,10,10,0.9\nnot,a,line\n")
    assert main(["track", "--dets", str(bad), "--out", str(tmp_path / "r.txt")]) == 2
    err = capsys.readouterr().err
    assert "bad.txt:2" in err and "Traceback" not in err
    ok = tmp_path / "ok.txt"
    ok.write_text("1,-1,0,0,10,10,0.9\n")
    assert main(["track", "--dets", str(ok), "--out", str(tmp_path / "r.txt"), "--tracker", "nope"]) == 2
    assert "unknown" in capsys.readouterr().err
    assert main(["track", "--dets", str(ok), "--out", str(tmp_path / "r.txt"), "--cmc"]) == 2
    assert "--images" in capsys.readouterr().err
    assert main(["track-eval", "--gt", str(empty), "--res", str(ok)]) == 2
    assert not (tmp_path / "r.txt").exists()
    capsys.readouterr()
    gt = tmp_path / "gt.txt"
    gt.write_text("1,1,0,0,10,10,1,-1,-1,-1\n")
    assert main(["track-eval", "--gt", str(gt), "--res", str(bad)]) == 2
    assert "bad.txt:2" in capsys.readouterr().err
    js = tmp_path / "m.json"
    assert main(["track-eval", "--gt", str(gt), "--res", str(empty), "--json", str(js)]) == 0  # no tracks: scored
    assert "no tracks" in capsys.readouterr().err
    m = json.loads(js.read_text())
    assert (m["FN"], m["FP"], m["MOTA"], m["HOTA"]) == (1, 0, 0.0, 0.0)


def test_cli_track_with_images_and_cmc(tmp_path, capsys):
    """--images gives the frame list; --cmc runs safeland.dynamic.egomotion between the frames."""
    pytest.importorskip("safeland.dynamic.egomotion")
    from safeland.io import write_png

    rng = np.random.default_rng(1)
    world = (rng.random((300, 400)) * 255).astype(np.uint8)
    import cv2

    world = cv2.GaussianBlur(world, (0, 0), 2.0)
    world = cv2.normalize(world, None, 0, 255, cv2.NORM_MINMAX)
    img_dir = tmp_path / "img1"
    lines = []
    for f in range(1, 7):
        shift = 4.0 * f
        m = np.float32([[1, 0, -shift], [0, 1, 0]])
        frame = cv2.warpAffine(world, m, (320, 240))
        write_png(img_dir / f"{f:06d}.png", np.repeat(frame[..., None], 3, axis=2))
        x = 100 - shift + 2 * f  # a walker moving +2 px/frame on the ground
        lines.append(f"{f},-1,{x:.2f},80,30,60,0.95,-1,-1,-1\n")
    lines.append("9,-1,0,0,5,5,0.9,-1,-1,-1\n")  # no image 9: ignored with a note
    det = tmp_path / "det.txt"
    det.write_text("".join(lines))
    out = tmp_path / "res.txt"
    rc = main(["track", "--dets", str(det), "--out", str(out), "--images", str(img_dir), "--cmc",
               "--tracker", "sort", "--min-hits", "1", "--no-progress"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "ignored" in cap.err
    res = read_mot(out)
    assert set(res.frame) <= set(range(1, 7)) and len(set(res.ids)) == 1
    # a frame of another size is refused before any ego-motion work, naming the file; nothing is written
    write_png(img_dir / "000004.png", np.zeros((200, 320, 3), np.uint8))
    out2 = tmp_path / "res2.txt"
    assert main(["track", "--dets", str(det), "--out", str(out2), "--images", str(img_dir), "--cmc",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "000004.png is 320x200 but the first frame is 320x240" in err and not out2.exists()


def test_cmc_tracks_the_motorbike_a_real_drone_follows(aeroscapes_root, tmp_path):
    """AeroScapes 001101: the drone follows a motorbike (the road moves about 160 px per frame, the bike about
    48). Boxes of its labelled person / bike / car regions as detections: with `--cmc` the tracks must keep
    about as many boxes as without (measured 99 and 104 of 176; 12 before the follow hypothesis)."""
    import cv2

    from safeland.cli import main
    from safeland.io import read_label_image
    from safeland.labels import get_label_map

    ids = {c.name: c.id for c in get_label_map("aeroscapes").classes}
    frames = tmp_path / "img1"
    frames.mkdir()
    rows = []
    for k in range(1, 38):
        (frames / f"{k:06d}.jpg").symlink_to(aeroscapes_root / "images" / f"001101_{k:03d}.jpg")
        mask = read_label_image(aeroscapes_root / "masks" / f"001101_{k:03d}.png")
        for name in ("person", "bike", "car"):
            n, _, stats, _ = cv2.connectedComponentsWithStats((mask == ids[name]).astype(np.uint8))
            rows += [f"{k},-1,{x},{y},{w},{h},1.0,-1,-1,-1" for x, y, w, h, a in stats[1:n] if a >= 30]
    (tmp_path / "det.txt").write_text("\n".join(rows) + "\n")
    kept = {}
    for cmc in (True, False):
        out = tmp_path / f"res_{cmc}.txt"
        args = ["track", "--dets", str(tmp_path / "det.txt"), "--images", str(frames), "--out", str(out),
                "--frame-rate", "5", "--no-progress"] + (["--cmc"] if cmc else [])
        assert main(args) == 0
        kept[cmc] = len(read_mot(out, kind="res"))
    assert len(rows) == 176 and kept[False] >= 90
    assert kept[True] >= 0.85 * kept[False], kept


# --------------------------------------------------------------------------------------------------
# Hostile MOT inputs (issue 19): work scales with the rows; bad frame numbers and ids are refused
# --------------------------------------------------------------------------------------------------

_FAR_FRAME = 100_000_000


def _run_cli(args: list[str], timeout_s: float = 30.0):
    """`python -m safeland ARGS` in a subprocess, killed after timeout_s (the old code ran for minutes)."""
    import subprocess
    import sys

    try:
        return subprocess.run([sys.executable, "-m", "safeland", *args], capture_output=True, text=True,
                              timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"safeland {' '.join(args[:1])} still ran after {timeout_s:.0f} s on a file with 2 rows")


def test_cli_track_one_row_at_a_far_frame_is_quick(tmp_path):
    det = tmp_path / "det.txt"
    det.write_text(f"1,-1,10,10,20,40,0.9\n2,-1,11,10,20,40,0.9\n{_FAR_FRAME},-1,500,10,20,40,0.9\n")
    out = tmp_path / "res.txt"
    r = _run_cli(["track", "--dets", str(det), "--out", str(out), "--tracker", "bytetrack", "--no-progress",
                  "--min-hits", "1"])
    assert r.returncode == 0, r.stderr
    res = read_mot(out)
    assert len(res) and set(res.frame.tolist()) <= {1, 2, _FAR_FRAME}
    assert f"over {_FAR_FRAME} frames" in r.stdout


def test_cli_track_eval_far_frame_in_gt_is_quick(tmp_path):
    gt = tmp_path / "gt.txt"
    gt.write_text(f"1,1,10,10,20,40,1,-1,-1,-1\n{_FAR_FRAME},2,10,10,20,40,1,-1,-1,-1\n")
    res = tmp_path / "res.txt"
    res.write_text("1,7,10,10,20,40,1,-1,-1,-1\n")
    r = _run_cli(["track-eval", "--gt", str(gt), "--res", str(res), "--json", str(tmp_path / "m.json")])
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "m.json").read_text())
    assert (m["TP"], m["FN"], m["FP"], m["num_frames"]) == (1, 1, 0, _FAR_FRAME)


def test_skipping_idle_frames_gives_the_same_tracks_as_running_them():
    """A sparse detection file tracked frame by frame (old way) and with idle gaps skipped: same rows."""
    rng = np.random.default_rng(1)
    rows = []
    for f in list(range(1, 30)) + list(range(200, 230)) + list(range(231, 240)):  # gaps: tracks die, and do not
        for k in range(3):
            x = 50 + 60 * k + 2 * (f % 100) + rng.normal(0, 0.5)
            rows.append([f, -1, x, 100 + 40 * k, 30, 60, 0.9])
    r = np.asarray(rows)
    n = len(r)
    dets = MotData(r[:, 0].astype(np.int64), np.full(n, -1), r[:, 2:6], r[:, 6], np.full(n, -1), np.full(n, -1.0))
    for name in sorted(TRACKERS):
        skipped = run_tracker_on_mot(dets, name, minimum_consecutive_frames=2)
        every = run_tracker_on_mot(dets, name, frames=list(range(1, 240)), minimum_consecutive_frames=2)
        assert len(skipped) > 100, name
        for a, b in ((skipped.frame, every.frame), (skipped.ids, every.ids), (skipped.boxes_xywh, every.boxes_xywh)):
            np.testing.assert_array_equal(a, b, err_msg=name)


@pytest.mark.parametrize("line,match", [
    ("-3,1,10,10,20,40,1", "frame number must be a whole number >= 1"),
    ("2.5,1,10,10,20,40,1", "frame number must be a whole number >= 1"),
    ("1e12,1,10,10,20,40,1", "is above"),
    ("5,1.5,10,10,20,40,1", "id must be a whole number"),
    ("5,-4,10,10,20,40,1", "track id -4 is negative"),
    ("1,1,12,12,20,40,1", "id 1 appears again in frame 1"),
])
def test_read_mot_refuses_bad_frames_ids_and_duplicates(tmp_path, line, match):
    p = tmp_path / "res.txt"
    p.write_text(f"1,1,10,10,20,40,1\n2,1,10,10,20,40,1\n{line}\n")
    with pytest.raises(SafelandError, match=rf"res\.txt:3: .*{match}"):
        read_mot(p, kind="res")


def test_cli_track_eval_refuses_negative_result_ids(tmp_path, capsys):
    """The old evaluator dropped rows with a negative id without a word."""
    gt = tmp_path / "gt.txt"
    gt.write_text("1,1,10,10,20,40,1,-1,-1,-1\n2,1,10,10,20,40,1,-1,-1,-1\n")
    res = tmp_path / "res.txt"
    res.write_text("1,3,10,10,20,40,1,-1,-1,-1\n2,-3,10,10,20,40,1,-1,-1,-1\n")
    assert main(["track-eval", "--gt", str(gt), "--res", str(res)]) == 2
    err = capsys.readouterr().err
    assert "res.txt:2: track id -3 is negative" in err and "Traceback" not in err


def test_track_cli_start_score_lets_a_low_scoring_detector_start_tracks(tmp_path, capsys):
    """det.txt of a detector scoring 0.45 (as `safeland detect`'s shipped detector does): ByteTrack's own start
    threshold (0.7) makes no track of it; `--start-score 0.3` (the detector's threshold) tracks the agent."""
    det = tmp_path / "det.txt"
    det.write_text("".join(f"{f},-1,{10 + 3 * f},20,20,20,0.45,-1,-1,-1\n" for f in range(1, 11)))
    assert main(["track", "--dets", str(det), "--out", str(tmp_path / "default.txt"), "--no-progress"]) == 0
    assert (tmp_path / "default.txt").read_text().strip() == ""
    assert main(["track", "--dets", str(det), "--out", str(tmp_path / "res.txt"), "--no-progress",
                 "--start-score", "0.3"]) == 0
    res = read_mot(tmp_path / "res.txt")
    assert len(res) >= 8 and set(res.ids.tolist()) == {1}
    assert main(["track", "--dets", str(det), "--out", str(tmp_path / "bad.txt"), "--start-score", "2"]) == 2
    assert not (tmp_path / "bad.txt").exists()
