"""Tracking benchmark on the shared MOT15 TUD sequences (SORT's public Faster R-CNN detections).

Prints:
1. the evaluator on the reference tracker's files (published: TUD-Campus MOTA 52.6 / IDF1 55.8,
   TUD-Stadtmitte 56.4 / 64.5);
2. every tracker with the `trackers` package defaults, and SORT with the original paper's settings;
3. with --tune: every tracker with parameters chosen by grid search (best MOTA) on the *other* TUD
   sequence, then scored on this one (there is no separate validation split; the two sequences
   validate each other);
4. tracking time per frame (median of 5 runs over the whole sequence, detections already in memory);
5. CMC demonstrations: a synthetic crossing under a shaking camera, TUD-Campus moved by simulated
   camera shake, and a rendered drone flight (safeland.sim) tracked with estimated ego-motion;
6. with --mot17: the MOT17 mini sequences (first 4-8 frames with images), moving-camera ones with
   and without camera-motion compensation from safeland.dynamic.egomotion.

    python benchmarks/bench_track.py [--tune] [--mot17] [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.dynamic.track import TRACKERS, evaluate_mot, read_mot, run_tracker_on_mot  # noqa: E402

SEQS = ("TUD-Campus", "TUD-Stadtmitte")
PUBLISHED_REF = {"TUD-Campus": (52.6, 55.8), "TUD-Stadtmitte": (56.4, 64.5)}
IOU_KEY = {"sort": "minimum_iou_threshold", "bytetrack": "minimum_iou_threshold", "ocsort": "minimum_iou_threshold",
           "botsort": "minimum_iou_threshold_first_assoc"}
GRID = {
    "min_score": (0.0, 0.3, 0.5, 0.7),
    "iou": (0.1, 0.2, 0.3, 0.5),
    "lost_track_buffer": (1, 10, 30),
    "minimum_consecutive_frames": (1, 2, 3),
}


def _row(name: str, m: dict, extra: str = "") -> str:
    return (f"{name:<38} {100 * m['HOTA']:6.1f} {100 * m['MOTA']:6.1f} {100 * m['IDF1']:6.1f} "
            f"{100 * m['recall']:6.1f} {100 * m['precision']:6.1f} {m['FP']:5d} {m['FN']:5d} {m['IDSW']:5d}  {extra}")


HEADER = f"{'':<38} {'HOTA':>6} {'MOTA':>6} {'IDF1':>6} {'Rcll':>6} {'Prcn':>6} {'FP':>5} {'FN':>5} {'IDSW':>5}"


def _kwargs(tracker: str, p: dict) -> tuple[float, dict]:
    kw = {IOU_KEY[tracker]: p["iou"], "lost_track_buffer": p["lost_track_buffer"],
          "minimum_consecutive_frames": p["minimum_consecutive_frames"]}
    return p["min_score"], kw


def _tune(tracker: str, dets, gt) -> tuple[dict, float]:
    best, best_mota = None, -np.inf
    keys = list(GRID)
    for values in itertools.product(*(GRID[k] for k in keys)):
        p = dict(zip(keys, values))
        s, kw = _kwargs(tracker, p)
        m = evaluate_mot(gt, run_tracker_on_mot(dets, tracker, min_score=s, **kw))
        if m["MOTA"] > best_mota + 1e-12:
            best, best_mota = p, m["MOTA"]
    return best, best_mota


def _time_per_frame_ms(dets, tracker: str, **kw) -> float:
    n = int(dets.frame.max())
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        run_tracker_on_mot(dets, tracker, **kw)
        times.append((time.perf_counter() - t0) / n * 1000)
    return statistics.median(times)


def _crossing_scene(n_frames: int = 40, seed: int = 0):
    """Two 40x80 px walkers crossing (6 px/frame each way) under a shaking camera (same as tests/test_track.py).

    Per frame the camera applies a known homography: rotation up to 3 deg about the image centre, shift
    up to 30 px, scale +-2 %. Returns per-frame (2, 4) xyxy boxes (0.5 px noise), the homographies and
    the ground truth as MotData.
    """
    from safeland.dynamic.track import MotData

    def sim(theta_deg, tx, ty, s, c=(320.0, 240.0)):
        t = np.radians(theta_deg)
        r = np.array([[s * np.cos(t), -s * np.sin(t), 0], [s * np.sin(t), s * np.cos(t), 0], [0, 0, 1.0]])
        cm = np.array([[1, 0, c[0]], [0, 1, c[1]], [0, 0, 1.0]])
        return np.array([[1, 0, tx], [0, 1, ty], [0, 0, 1.0]]) @ cm @ r @ np.linalg.inv(cm)

    rng = np.random.default_rng(seed)
    a0, b0, v = np.array([200.0, 236.0]), np.array([440.0, 244.0]), np.array([6.0, 0.0])
    m = np.eye(3)
    boxes, homs = [], {}
    for t in range(n_frames):
        if t:
            homs[t + 1] = sim(3 * np.sin(0.7 * t), 30 * np.sin(1.3 * t), 20 * np.cos(1.1 * t), 1 + 0.02 * np.sin(0.5 * t))
            m = homs[t + 1] @ m
        fb = []
        for c in (a0 + v * t, b0 - v * t):
            p = m @ np.array([c[0], c[1], 1.0])
            p = p[:2] / p[2]
            fb.append([p[0] - 20, p[1] - 40, p[0] + 20, p[1] + 40])
        boxes.append(np.asarray(fb) + rng.normal(0, 0.5, (2, 4)))
    xyxy = np.concatenate(boxes)
    xywh = np.concatenate([xyxy[:, :2], xyxy[:, 2:] - xyxy[:, :2]], axis=1)
    f = np.repeat(np.arange(1, n_frames + 1), 2)
    gt = MotData(f, np.tile([1, 2], n_frames), xywh, np.ones(len(f)), np.full(len(f), -1), np.full(len(f), -1.0))
    dets = MotData(f, np.full(len(f), -1), xywh, np.full(len(f), 0.9), np.full(len(f), -1), np.full(len(f), -1.0))
    return dets, homs, gt


def _synthetic() -> None:
    dets, homs, gt = _crossing_scene()
    print("\nSynthetic crossing under a shaking camera (40 frames, 2 objects; min hits 1)")
    print(HEADER + "  ids  ms/frame")
    for t in TRACKERS:
        for name, h in (("no CMC", None), ("CMC (true H)", homs)):
            res = run_tracker_on_mot(dets, t, homographies=h, minimum_consecutive_frames=1)
            ms = _time_per_frame_ms(dets, t, homographies=h, minimum_consecutive_frames=1)
            print(_row(f"{t} {name}", evaluate_mot(gt, res), f"{len(np.unique(res.ids)):3d}  {ms:.2f}"))


def _shaken(data_mot, cum: dict[int, np.ndarray]):
    """Boxes of a MotData as seen by a camera whose view at frame f is cum[f] @ (static view)."""
    from safeland.dynamic.track import MotData, warp_box_xyxy

    xyxy = data_mot.boxes_xyxy
    out = np.array([warp_box_xyxy(cum[int(f)], b) for f, b in zip(data_mot.frame, xyxy)])
    xywh = np.concatenate([out[:, :2], out[:, 2:] - out[:, :2]], axis=1)
    return MotData(data_mot.frame, data_mot.ids, xywh, data_mot.conf, data_mot.classes, data_mot.visibility)


def _tud_shaken(tud: Path) -> None:
    """TUD-Campus with a simulated shaking camera: real detections and gt, moved by known homographies."""
    rng = np.random.default_rng(0)
    gt = read_mot(tud / "TUD-Campus" / "gt" / "gt.txt", kind="gt")
    dets = read_mot(tud / "sort_frcnn_dets" / "TUD-Campus" / "det" / "det.txt", kind="det")
    n = int(max(gt.frame.max(), dets.frame.max()))
    cm = np.array([[1, 0, 320.0], [0, 1, 240.0], [0, 0, 1]])
    cum, homs, m = {1: np.eye(3)}, {}, np.eye(3)
    for f in range(2, n + 1):
        t, s = np.radians(rng.uniform(-2, 2)), 1 + rng.uniform(-0.02, 0.02)
        r = np.array([[s * np.cos(t), -s * np.sin(t), 0], [s * np.sin(t), s * np.cos(t), 0], [0, 0, 1.0]])
        sh = np.array([[1, 0, rng.uniform(-20, 20)], [0, 1, rng.uniform(-20, 20)], [0, 0, 1.0]])
        h = sh @ cm @ r @ np.linalg.inv(cm)
        m = h @ m
        cum[f], homs[f] = m, h
    gt_s, dets_s = _shaken(gt, cum), _shaken(dets, cum)
    print("\nTUD-Campus under a simulated shaking camera (per frame: rotation +-2 deg, shift +-20 px, "
          "scale +-2 %; real detections and gt moved by the same homographies), package defaults")
    print(HEADER)
    for t in TRACKERS:
        for name, h in (("no CMC", None), ("CMC (true H)", homs)):
            print(_row(f"{t} {name}", evaluate_mot(gt_s, run_tracker_on_mot(dets_s, t, homographies=h))))


def _sim_flight() -> None:
    """Rendered drone flight (safeland.sim) with walking/driving agents: no CMC, estimated H, true H."""
    from safeland.dynamic.egomotion import EgoMotion, boxes_to_mask
    from safeland.sim import simulate_sequence
    from safeland.dynamic.track import MotData

    fps = 5.0
    scen = simulate_sequence(seed=3, n_frames=30, fps=fps, size_px=(512, 384), altitude_m=30.0,
                             velocity_mps=(3.0, 2.0), yaw_rate_dps=8.0)
    shape = scen.frames[0].rgb.shape[:2]
    rows, per_frame = [], []
    for t in range(len(scen.frames)):
        fb = []
        for a in scen.agents:
            b = np.asarray(a.boxes_xyxy[t], dtype=np.float64)
            if np.isfinite(b).all() and a.visible_px[t] >= 20:
                fb.append(b)
                rows.append([t + 1, a.agent_id, b[0], b[1], b[2] - b[0], b[3] - b[1]])
        per_frame.append(np.asarray(fb).reshape(-1, 4))
    r = np.asarray(rows)
    n = len(r)
    gt = MotData(r[:, 0].astype(np.int64), r[:, 1].astype(np.int64), r[:, 2:6], np.ones(n), np.full(n, -1),
                 np.full(n, -1.0))
    noisy = r[:, 2:6] + np.random.default_rng(0).normal(0, 0.5, (n, 4))  # detector jitter
    dets = MotData(gt.frame, np.full(n, -1), noisy, np.full(n, 0.9), np.full(n, -1), np.full(n, -1.0))
    ego, est = EgoMotion(), {}
    t0 = time.perf_counter()
    for t, fr in enumerate(scen.frames):
        motion = ego.update(fr.rgb, mask=boxes_to_mask(per_frame[t], shape, pad_px=4))
        if motion.reliable:
            est[t + 1] = motion.H_prev_to_cur
    ego_ms = 1000 * (time.perf_counter() - t0) / len(scen.frames)
    true = {t + 2: scen.homographies_to_next[t] for t in range(len(scen.frames) - 1)}
    print(f"\nRendered flight (safeland.sim seed 3: 30 frames at {fps:g} fps, 512x384, 3.6 m/s, yaw 8 deg/s, "
          f"{len(scen.agents)} agents, gt boxes + 0.5 px noise as detections; min hits 1)")
    print(f"ego-motion: {len(est)}/{len(scen.frames) - 1} pairs reliable, {ego_ms:.0f} ms per frame")
    print(HEADER)
    for t in TRACKERS:
        for name, h in (("no CMC", None), ("CMC, estimated H", est), ("CMC, true H", true)):
            res = run_tracker_on_mot(dets, t, homographies=h, frame_rate=fps, minimum_consecutive_frames=1)
            print(_row(f"{t} {name}", evaluate_mot(gt, res)))


def _mot17(data: Path) -> None:
    from safeland.dynamic.egomotion import sequence_motion
    from safeland.io import numbered_images, read_image

    root = data / "tracking" / "mot17_mini" / "train"
    print("\nMOT17 mini (frames with images only; gt covers just those frames)")
    print(HEADER)
    for seq in sorted(p.name for p in root.iterdir() if p.is_dir()):
        d = root / seq
        images = numbered_images(d / "img1")
        frames = [f for f, _ in images]
        dets = read_mot(d / "det" / "det.txt", kind="det")
        dets = dets.subset(np.isin(dets.frame, frames))
        gt = read_mot(d / "gt" / "gt.txt", kind="gt")
        kw = {"frame_rate": 30.0, "minimum_consecutive_frames": 1}
        m = evaluate_mot(gt, run_tracker_on_mot(dets, "bytetrack", frames=frames, **kw), num_frames=len(frames))
        print(_row(f"{seq} bytetrack", m))
        if seq.split("-")[1] in ("05", "10", "11", "13"):  # moving camera
            t0 = time.perf_counter()
            motions = sequence_motion((read_image(p) for _, p in images),
                                      (dets.boxes_xyxy[dets.rows(f)] for f in frames))
            homs = {f: m.H_prev_to_cur for f, m in zip(frames, motions) if m.reliable}
            dt = (time.perf_counter() - t0) / max(len(images) - 1, 1)
            m = evaluate_mot(gt, run_tracker_on_mot(dets, "bytetrack", frames=frames, homographies=homs, **kw),
                             num_frames=len(frames))
            print(_row(f"{seq} bytetrack + CMC", m, f"({len(homs)}/{len(images) - 1} reliable H, "
                                                    f"{1000 * dt:.0f} ms per ego-motion pair)"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("SAFELAND_DATA", str(ROOT.parent / "shared" / "data")))
    ap.add_argument("--tune", action="store_true", help="grid search on the other sequence (about 5 min on 2 cores)")
    ap.add_argument("--mot17", action="store_true", help="also the MOT17 mini sequences (with egomotion CMC)")
    args = ap.parse_args()
    data = Path(args.data)
    tud = data / "tracking" / "mot15_tud"
    if not tud.is_dir():
        print(f"no data at {tud}; pass --data", file=sys.stderr)
        return 2
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    gts = {s: read_mot(tud / s / "gt" / "gt.txt", kind="gt") for s in SEQS}
    dets = {s: read_mot(tud / "sort_frcnn_dets" / s / "det" / "det.txt", kind="det") for s in SEQS}
    run_tracker_on_mot(dets[SEQS[0]], "sort")  # warm-up: imports

    print("Evaluator on the reference tracker (published MOTA / IDF1 in brackets)")
    print(HEADER)
    for s in SEQS:
        m = evaluate_mot(gts[s], read_mot(tud / s / "pymotmetrics_reference_tracker.txt"))
        print(_row(f"{s} reference", m, "[MOTA %.1f IDF1 %.1f]" % PUBLISHED_REF[s]))

    print("\nTrackers, `trackers` package defaults (frame_rate 30), all detections")
    print(HEADER + "  ms/frame")
    for s in SEQS:
        for t in TRACKERS:
            m = evaluate_mot(gts[s], run_tracker_on_mot(dets[s], t))
            print(_row(f"{s} {t}", m, f"{_time_per_frame_ms(dets[s], t):.2f}"))
        from trackers.utils.state_representations import XCYCSRStateEstimator

        paper = {"lost_track_buffer": 1, "minimum_consecutive_frames": 3, "minimum_iou_threshold": 0.3,
                 "state_estimator_class": XCYCSRStateEstimator}
        m = evaluate_mot(gts[s], run_tracker_on_mot(dets[s], "sort", box_source="state", **paper))
        print(_row(f"{s} sort (paper settings)", m, "max_age 1, min_hits 3, IoU 0.3, KF boxes"))

    _synthetic()
    _tud_shaken(tud)
    _sim_flight()

    if args.tune:
        print("\nTuned on the other sequence (grid: min_score, IoU, lost_track_buffer, min hits; best MOTA)")
        print(HEADER)
        for s in SEQS:
            other = SEQS[1 - SEQS.index(s)]
            for t in TRACKERS:
                p, mota_other = _tune(t, dets[other], gts[other])
                score, kw = _kwargs(t, p)
                m = evaluate_mot(gts[s], run_tracker_on_mot(dets[s], t, min_score=score, **kw))
                print(_row(f"{s} {t}", m, f"tuned on {other} (MOTA there {100 * mota_other:.1f}): {p}"))
    if args.mot17:
        _mot17(data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
