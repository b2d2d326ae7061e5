"""Multi-object tracking on top of the Apache-2.0 `trackers` package.

What lives here:

- `TRACKERS` / `create_tracker(name, **kwargs)`: SORT, ByteTrack, OC-SORT and BoT-SORT from `trackers`.
- `MultiObjectTracker.update(boxes_xyxy, scores, class_ids, homography=None) -> Tracks`: one frame in,
  confirmed tracks out, with camera-motion compensation (CMC) from a homography computed elsewhere
  (`safeland.egomotion`); it is passed in, never estimated here.
- MOTChallenge I/O: `read_mot` / `write_mot` (`frame,id,left,top,width,height,conf,x,y,z`).
- `evaluate_mot(gt, res)`: HOTA, CLEAR (MOTA...) and Identity (IDF1...) metrics computed with the
  `trackers.eval` functions (a re-implementation of TrackEval's metric code) on data prepared the way
  TrackEval's MOTChallenge loader prepares it.

How CMC is hooked into `trackers`:
every tracker in the package predicts its tracklets through `BaseTracker._predict_tracklets(tracklets,
timing)` at the top of `update()`, before any association. `MultiObjectTracker` wraps that method on its
own tracker instance: after the Kalman predict it maps each tracklet's state (mean and covariance) from
the previous frame's pixels to the current frame's pixels with the given homography H. Box centres are
mapped exactly through H; sizes, velocities and covariances through H's Jacobian at the box centre (a
first-order, per-box affine approximation: x-sizes scale by the norm of the Jacobian's first column,
y-sizes by the norm of its second). OC-SORT's observation history (last observations, direction
vector, frozen ORU state) is mapped too, so its observation-centric steps compare like with like.
BoT-SORT's own image-based CMC is switched off by default here (`enable_cmc=False`) so that one
ego-motion estimate is used for everything.

Coordinates are pixels of the current frame, boxes are xyxy (x1, y1, x2, y2) unless a name says xywh
(MOT files store left, top, width, height).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from safeland.errors import SafelandError
from safeland.registry import create_from
from safeland.io import atomic_path

__all__ = [
    "TRACKERS",
    "create_tracker",
    "MultiObjectTracker",
    "Tracks",
    "MotData",
    "read_mot",
    "write_mot",
    "evaluate_mot",
    "evaluate_mot_files",
    "warp_tracklets",
    "homography_jacobian",
    "run_tracker_on_mot",
]

# --------------------------------------------------------------------------------------------------
# Tracker registry
# --------------------------------------------------------------------------------------------------


def _sort(**kw: Any):
    from trackers import SORTTracker

    return SORTTracker(**kw)


def _bytetrack(**kw: Any):
    from trackers import ByteTrackTracker

    return ByteTrackTracker(**kw)


def _ocsort(**kw: Any):
    from trackers import OCSORTTracker

    return OCSORTTracker(**kw)


def _botsort(**kw: Any):
    from trackers import BoTSORTTracker

    # The homography comes from safeland.egomotion; BoT-SORT's own image-based CMC would estimate a second,
    # possibly different, camera motion (and needs the frames), so it is off unless asked for.
    kw.setdefault("enable_cmc", False)
    return BoTSORTTracker(**kw)


# name -> factory(**kwargs) returning a `trackers.core.base.BaseTracker`; kwargs are the trackers
# package's own constructor arguments (e.g. lost_track_buffer, minimum_iou_threshold, frame_rate).
TRACKERS: dict[str, Callable[..., Any]] = {
    "sort": _sort,
    "bytetrack": _bytetrack,
    "ocsort": _ocsort,
    "botsort": _botsort,
}


def create_tracker(name: str, **kwargs: Any):
    """Build one of the `trackers` package's trackers by name.

    Args:
        name: a key of `TRACKERS` ("sort", "bytetrack", "ocsort", "botsort").
        **kwargs: constructor arguments of that `trackers` class.

    Returns:
        A `trackers` BaseTracker instance (its `update` takes `supervision.Detections`).

    Raises:
        SafelandError: unknown name or argument.
    """
    return create_from(TRACKERS, str(name).lower(), "tracker (--tracker)", **kwargs)


# --------------------------------------------------------------------------------------------------
# Camera-motion compensation of tracklet states
# --------------------------------------------------------------------------------------------------


def _check_homography(h: Any, name: str = "homography") -> np.ndarray:
    h = np.asarray(h, dtype=np.float64)
    if h.shape != (3, 3):
        raise SafelandError(f"{name} must be a 3x3 matrix, got shape {h.shape}")
    if not np.isfinite(h).all():
        raise SafelandError(f"{name} contains NaN or infinite values; pass None when the ego-motion is unknown")
    if abs(np.linalg.det(h)) < 1e-12:
        raise SafelandError(f"{name} is singular; pass None when the ego-motion estimate is unreliable")
    return h


def _map_point(h: np.ndarray, x: float, y: float) -> tuple[float, float, float]:
    u = h[0, 0] * x + h[0, 1] * y + h[0, 2]
    v = h[1, 0] * x + h[1, 1] * y + h[1, 2]
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    return u, v, w


def homography_jacobian(h: np.ndarray, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """Image of a point under H and the 2x2 Jacobian of the mapping there.

    Args:
        h: (3, 3) float homography mapping previous-frame pixels to current-frame pixels.
        x, y: point in previous-frame pixels.

    Returns:
        (p, J): p float64 (2,) mapped point, J float64 (2, 2) with J[i, j] = d p_i / d (x, y)_j.
    """
    u, v, w = _map_point(h, x, y)
    if abs(w) < 1e-12:
        raise SafelandError("the homography maps a track to infinity; pass None when the ego-motion is unreliable")
    w2 = w * w
    jac = np.array(
        [
            [(h[0, 0] * w - u * h[2, 0]) / w2, (h[0, 1] * w - u * h[2, 1]) / w2],
            [(h[1, 0] * w - v * h[2, 0]) / w2, (h[1, 1] * w - v * h[2, 1]) / w2],
        ]
    )
    return np.array([u / w, v / w]), jac


# xyxy <-> (cx, cy, w, h): linear, so it carries means and covariances exactly.
_T_XYXY_TO_CWH = np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [-1, 0, 1, 0], [0, -1, 0, 1]], dtype=np.float64)
_T_CWH_TO_XYXY = np.linalg.inv(_T_XYXY_TO_CWH)


def _block(*blocks: np.ndarray) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    i = 0
    for b in blocks:
        k = b.shape[0]
        out[i : i + k, i : i + k] = b
        i += k
    return out


def _warp_xyxy_box(h: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Map one xyxy box: centre through H, width/height by the Jacobian column norms there."""
    box = np.asarray(box, dtype=np.float64).reshape(-1)
    if box.shape[0] < 4 or not np.isfinite(box[:4]).all():
        return box
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    p, jac = homography_jacobian(h, cx, cy)
    sx, sy = float(np.linalg.norm(jac[:, 0])), float(np.linalg.norm(jac[:, 1]))
    w, hh = (box[2] - box[0]) * sx, (box[3] - box[1]) * sy
    out = box.copy()
    out[:4] = [p[0] - w / 2, p[1] - hh / 2, p[0] + w / 2, p[1] + hh / 2]
    return out


def _warp_state(h: np.ndarray, kind: str, x: np.ndarray, p: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Map one Kalman state (and covariance) from the previous to the current frame.

    Args:
        h: (3, 3) homography.
        kind: "xyxy" (x1, y1, x2, y2, vx1, vy1, vx2, vy2), "xcycwh" (xc, yc, w, h, vxc, vyc, vw, vh) or
            "xcycsr" (xc, yc, s = area, r = w/h, vxc, vyc, vs).
        x: state vector, any shape with that many elements.
        p: (dim, dim) covariance or None.

    Returns:
        (x', p') with the same shapes.
    """
    shape = x.shape
    s = np.asarray(x, dtype=np.float64).reshape(-1).copy()
    if not np.isfinite(s).all():
        return x, p
    if kind == "xyxy":
        pos, vel = _T_XYXY_TO_CWH @ s[:4], _T_XYXY_TO_CWH @ s[4:8]
    elif kind == "xcycwh":
        pos, vel = s[:4].copy(), s[4:8].copy()
    else:  # xcycsr
        pos, vel = s[:4].copy(), s[4:7].copy()
    c, jac = homography_jacobian(h, pos[0], pos[1])
    sx, sy = float(np.linalg.norm(jac[:, 0])), float(np.linalg.norm(jac[:, 1]))
    if kind in ("xyxy", "xcycwh"):
        b = _block(jac, np.diag([sx, sy]))  # (cx, cy, w, h) block
        new_pos = np.array([c[0], c[1], pos[2] * sx, pos[3] * sy])
        new_vel = b @ vel
        if kind == "xyxy":
            a = _block(_T_CWH_TO_XYXY @ b @ _T_XYXY_TO_CWH, _T_CWH_TO_XYXY @ b @ _T_XYXY_TO_CWH)
            s[:4], s[4:8] = _T_CWH_TO_XYXY @ new_pos, _T_CWH_TO_XYXY @ new_vel
        else:
            a = _block(b, b)
            s[:4], s[4:8] = new_pos, new_vel
    else:
        area, ratio = sx * sy, (sx / sy if sy > 0 else 1.0)
        a = _block(jac, np.diag([area, ratio]), jac, np.array([[area]]))
        s[:4] = [c[0], c[1], pos[2] * area, pos[3] * ratio]
        s[4:7] = np.concatenate([jac @ vel[:2], [vel[2] * area]])
    p_new = None if p is None else a @ np.asarray(p, dtype=np.float64) @ a.T
    return s.reshape(shape), p_new


def _estimator_kind(estimator: Any) -> str | None:
    from trackers.utils.state_representations import (
        XCYCSRStateEstimator,
        XCYCWHStateEstimator,
        XYXYStateEstimator,
    )

    if isinstance(estimator, XYXYStateEstimator):
        return "xyxy"
    if isinstance(estimator, XCYCWHStateEstimator):
        return "xcycwh"
    if isinstance(estimator, XCYCSRStateEstimator):
        return "xcycsr"
    return None


def warp_tracklets(homography: np.ndarray, tracklets: list[Any]) -> int:
    """Map `trackers` tracklets from previous-frame to current-frame pixels, in place.

    Works for the XYXY, XCYCWH and XCYCSR Kalman states of the `trackers` package (SORT, ByteTrack,
    OC-SORT, BoT-SORT). OC-SORT's stored observations, direction vector and frozen state are mapped too.

    Args:
        homography: (3, 3) float homography, previous-frame pixels -> current-frame pixels.
        tracklets: tracklets of a `trackers` tracker (`tracker.tracks`).

    Returns:
        The number of tracklets whose state was mapped.
    """
    h = _check_homography(homography)
    done = 0
    for trk in tracklets:
        est = getattr(trk, "state_estimator", None)
        kind = _estimator_kind(est) if est is not None else None
        if kind is None:
            continue
        kf = est.kf
        kf.state, kf.state_covariance = _warp_state(h, kind, kf.state, kf.state_covariance)
        done += 1
        # OC-SORT keeps past observations (previous-frame pixels) for OCM / OCR / ORU.
        frozen = getattr(trk, "_frozen_state", None)
        if isinstance(frozen, dict) and "state" in frozen:
            frozen["state"], frozen["state_covariance"] = _warp_state(
                h, kind, frozen["state"], frozen.get("state_covariance")
            )
        for attr in ("last_observation", "previous_to_last_observation"):
            val = getattr(trk, attr, None)
            if val is not None:
                setattr(trk, attr, _warp_xyxy_box(h, val))
        obs = getattr(trk, "observations", None)
        if isinstance(obs, dict):
            for k in list(obs):
                obs[k] = _warp_xyxy_box(h, obs[k])
        vel = getattr(trk, "velocity", None)
        if vel is not None and hasattr(trk, "observations"):
            state_box = trk.get_state_bbox()
            _, jac = homography_jacobian(h, (state_box[0] + state_box[2]) / 2, (state_box[1] + state_box[3]) / 2)
            d = jac @ np.array([vel[1], vel[0]], dtype=np.float64)  # stored as (dy, dx)
            n = float(np.linalg.norm(d))
            if n > 1e-12:
                trk.velocity = np.array([d[1] / n, d[0] / n])
    return done


def _unproven(trk: Any) -> bool:
    """Never matched since it was started (every predict since then missed): it has no velocity yet."""
    return trk.age == trk.time_since_update


def _move_centre(kind: str, state: np.ndarray, d: np.ndarray) -> np.ndarray:
    """The state shifted by d = (dx, dy) with centre velocity d per frame (sizes and their rates kept)."""
    s = np.asarray(state, dtype=np.float64).reshape(-1).copy()
    if kind == "xyxy":
        s[[0, 2]] += d[0]
        s[[1, 3]] += d[1]
        s[[4, 6]], s[[5, 7]] = d[0], d[1]
    else:  # xcycwh and xcycsr both start (xc, yc, ., ., vxc, vyc, ...)
        s[0:2] += d
        s[4:6] = d
    return s.reshape(np.shape(state))


def follow_unproven_tracklets(tracklets: list[Any], before: dict[int, np.ndarray], detections_xyxy: np.ndarray) -> int:
    """For tracklets never matched since they were started, keep the better of two motion hypotheses.

    A tracklet seen once has no velocity yet, and CMC (`warp_tracklets`) then predicts it where the ground
    under it goes. That is right for an agent standing or walking on the ground, and wrong for one the camera
    follows, which stays nearly still in the image while the ground races past. For each such tracklet whose
    warped box overlaps no current detection while its unwarped box (`before`, its box before the warp)
    overlaps one, this moves the state to the unwarped box with the matching velocity (moving with the
    camera), so that the next frames' warps predict it right too.

    Returns:
        The number of tracklets moved to the follow hypothesis.
    """
    if not len(detections_xyxy):
        return 0
    moved = 0
    for trk in tracklets:
        if id(trk) not in before or not _unproven(trk):
            continue
        est = getattr(trk, "state_estimator", None)
        kind = _estimator_kind(est) if est is not None else None
        if kind is None:
            continue
        unwarped, warped = before[id(trk)], np.asarray(trk.get_state_bbox(), dtype=np.float64)
        # only where the ground hypothesis cannot be matched at all: a shaking camera (whose motion does not
        # persist) leaves the warped box overlapping, and keeps the usual CMC
        iou_warped, iou_unwarped = _box_iou(np.stack([warped, unwarped]), detections_xyxy).max(axis=1)
        if iou_warped > 0 or iou_unwarped == 0:
            continue
        d = 0.5 * (unwarped[:2] + unwarped[2:4]) - 0.5 * (warped[:2] + warped[2:4])
        est.kf.state = _move_centre(kind, est.kf.state, d)
        moved += 1
    return moved


# --------------------------------------------------------------------------------------------------
# The per-frame tracker
# --------------------------------------------------------------------------------------------------


@dataclass
class Tracks:
    """Confirmed tracks of one frame.

    Attributes:
        boxes_xyxy: float64 (M, 4) pixel boxes (the matched detections' boxes, or the Kalman states with
            `box_source="state"`).
        ids: int64 (M,) track ids, >= 1, stable over time.
        scores: float64 (M,) detection scores of the matched detections.
        class_ids: int64 (M,) class ids (-1 where none were given).
        det_index: int64 (M,) index of the matched detection in the `update` input.
    """

    boxes_xyxy: np.ndarray
    ids: np.ndarray
    scores: np.ndarray
    class_ids: np.ndarray
    det_index: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.shape[0])


class MultiObjectTracker:
    """Frame-by-frame tracking with camera-motion compensation.

    Example:
        >>> mot = MultiObjectTracker("bytetrack")
        >>> tracks = mot.update(boxes_xyxy, scores, homography=H_prev_to_cur)   # doctest: +SKIP

    Args:
        tracker: a key of `TRACKERS`.
        box_source: "detection" (output the matched detection's box, as the `trackers` package does) or
            "state" (output the Kalman state after the update, as the original SORT code does).
        **tracker_kwargs: constructor arguments of the `trackers` class (e.g. `minimum_iou_threshold`,
            `lost_track_buffer`, `frame_rate`).
    """

    def __init__(self, tracker: str = "bytetrack", box_source: str = "detection", **tracker_kwargs: Any) -> None:
        if box_source not in ("detection", "state"):
            raise SafelandError(f"box_source must be 'detection' or 'state', got {box_source!r}")
        self.name = str(tracker).lower()
        self.box_source = box_source
        self.tracker = create_tracker(self.name, **tracker_kwargs)
        if not hasattr(self.tracker, "_predict_tracklets"):  # pragma: no cover - guards a trackers API change
            raise SafelandError("the installed 'trackers' package has no _predict_tracklets hook; install trackers>=2.6")
        self._pending_h: np.ndarray | None = None
        self._pending_boxes = np.zeros((0, 4))
        self.frames_compensated = 0  # updates in which a homography was applied to live tracks
        self.followed = 0  # unproven tracklets moved to the follow-the-camera hypothesis
        original = self.tracker._predict_tracklets

        def predict_then_compensate(tracklets: list[Any], timing: Any) -> None:
            original(tracklets, timing)
            if self._pending_h is not None and tracklets:
                before = {id(t): np.asarray(t.get_state_bbox(), dtype=np.float64) for t in tracklets if _unproven(t)}
                warp_tracklets(self._pending_h, tracklets)
                self.followed += follow_unproven_tracklets(tracklets, before, self._pending_boxes)
                self.frames_compensated += 1

        # Instance attribute shadows the class method: only this tracker object is affected.
        self.tracker._predict_tracklets = predict_then_compensate

    def reset(self) -> None:
        """Forget all tracks and restart ids (new video)."""
        self.tracker.reset()
        self.frames_compensated = 0
        self.followed = 0

    def update(
        self,
        boxes_xyxy: np.ndarray,
        scores: np.ndarray | None = None,
        class_ids: np.ndarray | None = None,
        homography: np.ndarray | None = None,
    ) -> Tracks:
        """Advance one frame.

        Args:
            boxes_xyxy: float (N, 4) detections (x1, y1, x2, y2) in current-frame pixels; N may be 0.
            scores: float (N,) detection confidences in [0, 1]; None = all 1.
            class_ids: int (N,) class ids, or None.
            homography: (3, 3) float, maps previous-frame pixels to current-frame pixels (from the
                ego-motion component); None = static camera / unknown motion. Applied to every live
                track's predicted state before association.

        Returns:
            `Tracks` of the confirmed tracks matched in this frame.
        """
        import supervision as sv

        boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4) if np.size(boxes_xyxy) else np.zeros((0, 4))
        n = boxes.shape[0]
        if not np.isfinite(boxes).all():
            raise SafelandError("detection boxes contain NaN or infinite values")
        if n and ((boxes[:, 2] < boxes[:, 0]).any() or (boxes[:, 3] < boxes[:, 1]).any()):
            raise SafelandError("detection boxes must be x1, y1, x2, y2 with x2 >= x1 and y2 >= y1")
        sc = np.ones(n) if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
        if sc.shape[0] != n:
            raise SafelandError(f"got {n} boxes but {sc.shape[0]} scores; pass one score per box")
        cls = np.full(n, -1, dtype=np.int64) if class_ids is None else np.asarray(class_ids, dtype=np.int64).reshape(-1)
        if cls.shape[0] != n:
            raise SafelandError(f"got {n} boxes but {cls.shape[0]} class ids; pass one class id per box")
        self._pending_h = None if homography is None else _check_homography(homography)
        self._pending_boxes = boxes
        if n:
            dets = sv.Detections(xyxy=boxes.astype(np.float32), confidence=sc.astype(np.float32), class_id=cls)
            dets.data["det_index"] = np.arange(n)
        else:
            dets = sv.Detections.empty()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                out = self.tracker.update(dets)
        finally:
            self._pending_h = None
        tid = np.asarray(out.tracker_id if out.tracker_id is not None else [], dtype=np.int64)
        keep = tid >= 0
        if len(out) == 0 or not keep.any():
            z = np.zeros(0, dtype=np.int64)
            return Tracks(np.zeros((0, 4)), z, np.zeros(0), z.copy(), z.copy())
        idx = np.asarray(out.data["det_index"], dtype=np.int64)[keep]
        ids = tid[keep] + 1  # trackers counts from 0; MOT files conventionally start at 1
        out_boxes = boxes[idx].copy()
        if self.box_source == "state":
            by_id = {t.tracker_id: t for t in self.tracker.tracks}
            for k, i in enumerate(tid[keep]):
                if int(i) in by_id:
                    out_boxes[k] = np.asarray(by_id[int(i)].get_state_bbox(), dtype=np.float64)
        return Tracks(out_boxes, ids, sc[idx], cls[idx], idx)


# --------------------------------------------------------------------------------------------------
# MOTChallenge files
# --------------------------------------------------------------------------------------------------


@dataclass
class MotData:
    """Rows of a MOTChallenge file (det.txt, gt.txt or a tracker result), one entry per box.

    Attributes:
        frame: int64 (N,) 1-based frame numbers.
        ids: int64 (N,) track ids (-1 for detections).
        boxes_xywh: float64 (N, 4) left, top, width, height in pixels.
        conf: float64 (N,) detection score, or the gt 'consider' flag (0 = ignore).
        classes: int64 (N,) class ids (MOT16+ gt: 1 = pedestrian; -1 where the file has none).
        visibility: float64 (N,) gt visibility ratio (-1 where unknown).
        path: file it was read from ("" when built in memory).
    """

    frame: np.ndarray
    ids: np.ndarray
    boxes_xywh: np.ndarray
    conf: np.ndarray
    classes: np.ndarray
    visibility: np.ndarray
    path: str = ""
    _index: dict[int, np.ndarray] | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @property
    def boxes_xyxy(self) -> np.ndarray:
        """float64 (N, 4) x1, y1, x2, y2."""
        b = self.boxes_xywh
        return np.concatenate([b[:, :2], b[:, :2] + b[:, 2:4]], axis=1)

    def frames(self) -> np.ndarray:
        """Sorted unique frame numbers present."""
        return np.unique(self.frame)

    def rows(self, frame: int) -> np.ndarray:
        """int64 indices of the rows of one frame (empty if none)."""
        if self._index is None:
            order = np.argsort(self.frame, kind="stable")
            f = self.frame[order]
            uniq, start = np.unique(f, return_index=True)
            ends = list(start[1:]) + [len(f)]
            self._index = {int(u): order[s:e] for u, s, e in zip(uniq, start, ends)}
        return self._index.get(int(frame), np.zeros(0, dtype=np.int64))

    def subset(self, mask: np.ndarray) -> "MotData":
        """Rows where `mask` (bool (N,)) is true."""
        return MotData(self.frame[mask], self.ids[mask], self.boxes_xywh[mask], self.conf[mask],
                       self.classes[mask], self.visibility[mask], self.path)


def read_mot(path: str | os.PathLike, kind: str = "res", gt_format: str = "auto") -> MotData:
    """Read a MOTChallenge text file.

    Lines are `frame,id,left,top,width,height[,conf[,x|class[,y|visibility[,z]]]]` (comma, or
    whitespace, separated). Blank lines and lines starting with '#' are skipped.

    Args:
        path: the file.
        kind: "det", "gt" or "res" (used in messages and for column meaning, see `gt_format`).
        gt_format: for gt files, "mot16" (columns 8, 9 = class, visibility: MOT16/17/20), "mot15"
            (columns 8-10 = world x, y, z, no classes) or "auto": MOT16+ when every line has exactly 9
            values, MOT15 otherwise (MOT15 gt lines have 10). Det/res files never carry classes.

    Returns:
        `MotData`.

    Raises:
        SafelandError: missing file, no data lines, or a malformed line (named as file:line).
    """
    p = Path(path)
    if not p.is_file():
        raise SafelandError(f"{p}: no such {kind} file; check the path")
    if gt_format not in ("auto", "mot15", "mot16"):
        raise SafelandError(f"gt_format must be 'auto', 'mot15' or 'mot16', got {gt_format!r}")
    rows: list[list[float]] = []
    ncols: set[int] = set()
    with open(p, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            parts = [t for t in (s.split(",") if "," in s else s.split()) if t.strip() != ""]
            if len(parts) < 6:
                raise SafelandError(
                    f"{p}:{lineno}: expected at least 6 comma-separated values "
                    f"(frame,id,left,top,width,height,...), got {len(parts)}"
                )
            try:
                vals = [float(t) for t in parts[:10]]
            except ValueError:
                raise SafelandError(f"{p}:{lineno}: non-numeric value in {s[:80]!r}; fix or delete this line") from None
            if not all(math.isfinite(v) for v in vals[:7]):
                raise SafelandError(f"{p}:{lineno}: NaN or infinite value; fix or delete this line")
            if vals[0] < 1 or vals[0] != int(vals[0]):
                raise SafelandError(f"{p}:{lineno}: frame number must be a whole number >= 1, got {parts[0]}")
            if vals[1] != int(vals[1]):
                raise SafelandError(f"{p}:{lineno}: id must be a whole number, got {parts[1]}")
            if vals[4] < 0 or vals[5] < 0:
                raise SafelandError(f"{p}:{lineno}: negative box width or height ({parts[4]}, {parts[5]})")
            ncols.add(len(parts))
            vals += [-1.0] * (10 - len(vals))
            if len(parts) < 7:
                vals[6] = 1.0
            rows.append(vals)
    if not rows:
        raise SafelandError(f"{p}: the {kind} file has no data lines; is it the right file?")
    a = np.asarray(rows, dtype=np.float64)
    if kind in ("gt", "res") and np.all(a[:, 1] == -1):  # MOTChallenge detections carry id -1
        raise SafelandError(f"{p}: every id is -1, so this is a detection file, not a {kind} file with tracks; "
                            f"pass the {'ground truth (gt/gt.txt)' if kind == 'gt' else 'tracker output'} instead")
    with_classes = kind == "gt" and (gt_format == "mot16" or (gt_format == "auto" and ncols == {9}))
    return MotData(
        frame=a[:, 0].astype(np.int64),
        ids=a[:, 1].astype(np.int64),
        boxes_xywh=a[:, 2:6].copy(),
        conf=a[:, 6].copy(),
        classes=a[:, 7].astype(np.int64) if with_classes else np.full(len(a), -1, dtype=np.int64),
        visibility=a[:, 8].copy() if with_classes else np.full(len(a), -1.0),
        path=str(p),
    )


def write_mot(path: str | os.PathLike, frame: np.ndarray, ids: np.ndarray, boxes_xywh: np.ndarray,
              conf: np.ndarray | None = None) -> Path:
    """Write a MOTChallenge result file atomically (`frame,id,left,top,width,height,conf,-1,-1,-1`).

    Args:
        path: destination.
        frame: int (N,) 1-based frames.
        ids: int (N,) track ids.
        boxes_xywh: float (N, 4) left, top, width, height in pixels.
        conf: float (N,) scores, or None (written as 1).

    Returns:
        The path written.
    """
    frame = np.asarray(frame, dtype=np.int64).reshape(-1)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    boxes = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    conf = np.ones(len(frame)) if conf is None else np.asarray(conf, dtype=np.float64).reshape(-1)
    if not (len(frame) == len(ids) == len(boxes) == len(conf)):
        raise SafelandError("write_mot: frame, ids, boxes and conf must have the same length")
    order = np.lexsort((ids, frame))
    lines = [
        f"{frame[i]},{ids[i]},{boxes[i, 0]:.3f},{boxes[i, 1]:.3f},{boxes[i, 2]:.3f},{boxes[i, 3]:.3f},"
        f"{conf[i]:.5g},-1,-1,-1\n"
        for i in order
    ]
    with atomic_path(path) as tmp:
        tmp.write_text("".join(lines), encoding="utf-8")
    return Path(path)


def run_tracker_on_mot(
    dets: MotData,
    tracker: str = "sort",
    min_score: float = 0.0,
    frames: list[int] | None = None,
    homographies: dict[int, np.ndarray] | None = None,
    progress: bool = False,
    box_source: str = "detection",
    **tracker_kwargs: Any,
) -> MotData:
    """Track a whole detection file.

    Args:
        dets: detections (`read_mot(..., kind="det")`).
        tracker: a key of `TRACKERS`.
        min_score: detections with conf < min_score are dropped first.
        frames: frame numbers to process in order (default 1..max frame in `dets`), so frames without
            detections still advance the trackers' clocks.
        homographies: frame -> (3, 3) homography from the previous frame to that frame (optional).
        progress: show a tqdm progress bar on stderr.
        box_source: see `MultiObjectTracker`.
        **tracker_kwargs: passed to the `trackers` class.

    Returns:
        `MotData` of the tracks (ids >= 1, conf = detection score).
    """
    mot = MultiObjectTracker(tracker, box_source=box_source, **tracker_kwargs)
    if frames is None:
        frames = list(range(1, int(dets.frame.max()) + 1)) if len(dets) else []
    keep_score = dets.conf >= min_score
    xyxy = dets.boxes_xyxy
    out_f, out_id, out_box, out_conf = [], [], [], []
    it = frames
    if progress:
        from tqdm import tqdm

        it = tqdm(frames, desc=f"track ({tracker})", unit="frame")
    for f in it:
        r = dets.rows(f)
        r = r[keep_score[r]]
        h = homographies.get(f) if homographies else None
        t = mot.update(xyxy[r], dets.conf[r], homography=h)
        if len(t):
            out_f.append(np.full(len(t), f))
            out_id.append(t.ids)
            b = t.boxes_xyxy
            out_box.append(np.concatenate([b[:, :2], b[:, 2:4] - b[:, :2]], axis=1))
            out_conf.append(t.scores)
    if not out_f:
        z = np.zeros(0, dtype=np.int64)
        return MotData(z, z.copy(), np.zeros((0, 4)), np.zeros(0), z.copy(), np.zeros(0))
    n = sum(len(x) for x in out_f)
    return MotData(np.concatenate(out_f).astype(np.int64), np.concatenate(out_id).astype(np.int64),
                   np.concatenate(out_box), np.concatenate(out_conf), np.full(n, -1, dtype=np.int64),
                   np.full(n, -1.0))


# --------------------------------------------------------------------------------------------------
# Evaluation (TrackEval's MOTChallenge preprocessing + trackers.eval metric functions)
# --------------------------------------------------------------------------------------------------

_PEDESTRIAN = 1
_DISTRACTORS = (2, 7, 8, 12)  # person_on_vehicle, static_person, distractor, reflection (MOT16/17/20)


def _box_iou(a: np.ndarray, b: np.ndarray, box_format: str = "xyxy") -> np.ndarray:
    """Pairwise IoU (len(a), len(b)) of two box sets, by the `trackers` package."""
    from trackers.eval import box_iou

    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    return np.asarray(box_iou(a, b, box_format=box_format), dtype=np.float64)


def _prepare(gt: MotData, res: MotData, num_frames: int | None) -> dict[str, Any]:
    """Per-frame ids and IoU matrices, as TrackEval's MotChallenge2DBox builds them.

    MOT15-style gt (no class column, i.e. every class -1) keeps every row whose flag is not 0; MOT16+ gt
    keeps pedestrians (class 1) with flag != 0 and removes tracker boxes matched (Hungarian, IoU >= 0.5)
    to distractor-class rows before scoring.
    """
    from scipy.optimize import linear_sum_assignment

    mot15 = bool((gt.classes == -1).all())
    frames_all = np.concatenate([gt.frame, res.frame]) if len(res) else gt.frame
    n_frames = int(num_frames) if num_frames is not None else int(frames_all.max()) if len(frames_all) else 0
    gt_valid = (gt.conf != 0) if mot15 else ((gt.conf != 0) & (gt.classes == _PEDESTRIAN))
    gt_ids_sorted = np.unique(gt.ids[gt_valid])
    res_ids_sorted = np.unique(res.ids[res.ids >= 0]) if len(res) else np.zeros(0, dtype=np.int64)
    gmap = {int(v): i for i, v in enumerate(gt_ids_sorted)}
    tmap = {int(v): i for i, v in enumerate(res_ids_sorted)}
    out_g, out_t, out_s = [], [], []
    n_gt = n_tr = 0
    for f in range(1, n_frames + 1):
        gr = gt.rows(f)
        tr = res.rows(f) if len(res) else np.zeros(0, dtype=np.int64)
        tr = tr[res.ids[tr] >= 0]
        t_ids = res.ids[tr]
        if len(np.unique(t_ids)) != len(t_ids):
            dup = t_ids[np.argmax([np.sum(t_ids == v) for v in t_ids])]
            raise SafelandError(f"{res.path or 'result'}: track id {dup} appears twice in frame {f}; "
                                "each id may occur once per frame")
        t_boxes = res.boxes_xywh[tr]
        if not mot15 and len(tr) and len(gr):
            dmask = np.isin(gt.classes[gr], _DISTRACTORS)
            if dmask.any():
                iou = _box_iou(gt.boxes_xywh[gr], t_boxes, "xywh")
                iou[iou < 0.5 - np.finfo(float).eps] = 0
                mr, mc = linear_sum_assignment(-iou)
                ok = iou[mr, mc] > np.finfo(float).eps
                mr, mc = mr[ok], mc[ok]
                drop = mc[dmask[mr]]
                keep = np.ones(len(tr), dtype=bool)
                keep[drop] = False
                t_ids, t_boxes = t_ids[keep], t_boxes[keep]
        gv = gr[gt_valid[gr]]
        g_ids = np.array([gmap[int(v)] for v in gt.ids[gv]], dtype=np.intp)
        t_rm = np.array([tmap[int(v)] for v in t_ids], dtype=np.intp)
        out_g.append(g_ids)
        out_t.append(t_rm)
        out_s.append(_box_iou(gt.boxes_xywh[gv], t_boxes, "xywh"))
        n_gt += len(g_ids)
        n_tr += len(t_rm)
    return {"gt_ids": out_g, "tracker_ids": out_t, "similarity_scores": out_s, "num_frames": n_frames,
            "num_gt_ids": len(gmap), "num_tracker_ids": len(tmap), "num_gt_dets": n_gt,
            "num_tracker_dets": n_tr, "num_timesteps": n_frames, "mot15": mot15}


def evaluate_mot(gt: MotData, res: MotData, iou_threshold: float = 0.5, num_frames: int | None = None) -> dict:
    """Score a tracking result against ground truth.

    Args:
        gt: ground truth (`read_mot(..., kind="gt")`).
        res: tracker output (`read_mot(..., kind="res")`); may be empty.
        iou_threshold: IoU needed for a match in CLEAR (MOTA) and Identity (IDF1) metrics; HOTA always
            averages over alpha = 0.05, 0.10, ..., 0.95.
        num_frames: sequence length (default: last frame in either file).

    Returns:
        dict of floats in [0, 1] (HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr, LocA, MOTA (can be < 0),
        MOTP, IDF1, IDR, IDP, recall, precision) and counts (TP, FP, FN, IDSW, MT, PT, ML, Frag, IDTP,
        IDFP, IDFN, num_frames, num_gt_dets, num_gt_ids, num_tracker_dets, num_tracker_ids).
    """
    from trackers.eval import compute_clear_metrics, compute_hota_metrics, compute_identity_metrics

    if not (0.0 < iou_threshold <= 1.0):
        raise SafelandError(f"--iou must be in (0, 1], got {iou_threshold}")
    d = _prepare(gt, res, num_frames)
    args = (d["gt_ids"], d["tracker_ids"], d["similarity_scores"])
    clear = compute_clear_metrics(*args, threshold=iou_threshold)
    ident = compute_identity_metrics(*args, threshold=iou_threshold)
    hota = compute_hota_metrics(*args)

    def f(x: Any) -> float:
        return float(np.mean(x)) if np.ndim(x) else float(x)

    return {
        "HOTA": f(hota["HOTA"]), "DetA": f(hota["DetA"]), "AssA": f(hota["AssA"]),
        "DetRe": f(hota["DetRe"]), "DetPr": f(hota["DetPr"]), "AssRe": f(hota["AssRe"]),
        "AssPr": f(hota["AssPr"]), "LocA": f(hota["LocA"]),
        "MOTA": float(clear["MOTA"]), "MOTP": float(clear["MOTP"]),
        "IDF1": float(ident["IDF1"]), "IDR": float(ident["IDR"]), "IDP": float(ident["IDP"]),
        "recall": float(clear["CLR_Re"]), "precision": float(clear["CLR_Pr"]),
        "TP": int(clear["CLR_TP"]), "FP": int(clear["CLR_FP"]), "FN": int(clear["CLR_FN"]),
        "IDSW": int(clear["IDSW"]), "MT": int(clear["MT"]), "PT": int(clear["PT"]), "ML": int(clear["ML"]),
        "Frag": int(clear["Frag"]), "IDTP": int(ident["IDTP"]), "IDFP": int(ident["IDFP"]),
        "IDFN": int(ident["IDFN"]), "num_frames": d["num_frames"], "num_gt_dets": d["num_gt_dets"],
        "num_gt_ids": d["num_gt_ids"], "num_tracker_dets": d["num_tracker_dets"],
        "num_tracker_ids": d["num_tracker_ids"], "iou_threshold": float(iou_threshold),
        "gt_format": "MOT15 (no classes)" if d["mot15"] else "MOT16+ (pedestrian class, distractors removed)",
    }


def evaluate_mot_files(gt_path: str | os.PathLike, res_path: str | os.PathLike, iou_threshold: float = 0.5,
                       num_frames: int | None = None, gt_format: str = "auto") -> dict:
    """`evaluate_mot` on two files. A result file without data lines scores as 'no tracks'.

    Args:
        gt_path: gt.txt (see `read_mot` for `gt_format`).
        res_path: tracker output.
        iou_threshold, num_frames: see `evaluate_mot`.
        gt_format: "auto", "mot15" or "mot16".
    """
    gt = read_mot(gt_path, kind="gt", gt_format=gt_format)
    rp = Path(res_path)
    if rp.is_file() and not any(
        ln.strip() and not ln.lstrip().startswith("#")
        for ln in rp.read_text(encoding="utf-8", errors="replace").splitlines()
    ):
        z = np.zeros(0, dtype=np.int64)
        res = MotData(z, z.copy(), np.zeros((0, 4)), np.zeros(0), z.copy(), np.zeros(0), str(rp))
    else:
        res = read_mot(rp, kind="res")
    return evaluate_mot(gt, res, iou_threshold=iou_threshold, num_frames=num_frames)
