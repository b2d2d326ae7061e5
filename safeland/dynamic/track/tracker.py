"""The per-frame tracker: `MultiObjectTracker.update(boxes_xyxy, scores, class_ids, homography) -> Tracks`, and
`run_tracker_on_mot` for a whole detection file.

Camera-motion compensation: every `trackers` tracker predicts its tracklets at the top of `update()`, before
any association; right after that predict (`trackers_adapter.hook_predict`) the tracklets' states are mapped
from the previous frame's pixels to the current frame's with the given homography (`safeland.dynamic.track.cmc`).
BoT-SORT's own image-based CMC is switched off by default (`registry`) so that one ego-motion estimate is
used for everything.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeland.errors import SafelandError
from safeland.dynamic.track import trackers_adapter as adapter
from safeland.dynamic.track.cmc import check_homography, follow_unproven_tracklets, unwarped_boxes, warp_tracklets
from safeland.dynamic.track.mot import MotData, empty_mot
from safeland.dynamic.track.registry import create_tracker

__all__ = ["Tracks", "MultiObjectTracker", "run_tracker_on_mot"]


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
        self._pending_h: np.ndarray | None = None
        self._pending_boxes = np.zeros((0, 4))
        self.frames_compensated = 0  # updates in which a homography was applied to live tracks
        self.followed = 0  # unproven tracklets moved to the follow-the-camera hypothesis
        adapter.hook_predict(self.tracker, self._compensate)

    def _compensate(self, tracklets: list[Any]) -> None:
        """Called by the tracker right after its Kalman predict, before association."""
        if self._pending_h is not None and tracklets:
            before = unwarped_boxes(tracklets)
            warp_tracklets(self._pending_h, tracklets)
            self.followed += follow_unproven_tracklets(tracklets, before, self._pending_boxes)
            self.frames_compensated += 1

    @property
    def has_live_tracks(self) -> bool:
        """Whether the tracker holds any tracklet (confirmed, tentative or lost but kept)."""
        return len(adapter.tracklets(self.tracker)) > 0

    def skip_idle_frames(self, n: int) -> None:
        """Account for `n` frames without detections while no tracklet is alive (what `n` empty `update`s
        would do, without running them: a sparse sequence costs its rows, not its frame numbers)."""
        adapter.count_idle_frames(self.tracker, n)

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
        self._pending_h = None if homography is None else check_homography(homography)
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
            by_id = {adapter.tracklet_id(t): t for t in adapter.tracklets(self.tracker)}
            for k, i in enumerate(tid[keep]):
                if int(i) in by_id:
                    out_boxes[k] = adapter.state_box(by_id[int(i)])
        return Tracks(out_boxes, ids, sc[idx], cls[idx], idx)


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

    Work scales with the rows, not with the largest frame number: frames without detections are run while
    tracklets are alive (they age and expire); once none is, the rest of the gap is skipped in one step
    (`MultiObjectTracker.skip_idle_frames`), with the same tracks as running every frame.

    Args:
        dets: detections (`read_mot(..., kind="det")`).
        tracker: a key of `TRACKERS`.
        min_score: detections with conf < min_score are dropped first.
        frames: frame numbers to process, in order (default: every frame from 1 to the last frame of `dets`),
            so frames without detections still advance the trackers' clocks.
        homographies: frame -> (3, 3) homography from the previous frame to that frame (optional).
        progress: show a tqdm progress bar on stderr (over the frames with detections when `frames` is None).
        box_source: see `MultiObjectTracker`.
        **tracker_kwargs: passed to the `trackers` class.

    Returns:
        `MotData` of the tracks (ids >= 1, conf = detection score).
    """
    mot = MultiObjectTracker(tracker, box_source=box_source, **tracker_kwargs)
    keep_score = dets.conf >= min_score
    xyxy = dets.boxes_xyxy
    out_f, out_id, out_box, out_conf = [], [], [], []

    def step(f: int, r: np.ndarray) -> None:
        h = homographies.get(f) if homographies else None
        t = mot.update(xyxy[r], dets.conf[r], homography=h)
        if len(t):
            out_f.append(np.full(len(t), f))
            out_id.append(t.ids)
            b = t.boxes_xyxy
            out_box.append(np.concatenate([b[:, :2], b[:, 2:4] - b[:, :2]], axis=1))
            out_conf.append(t.scores)

    with_dets = [int(f) for f in np.unique(dets.frame[keep_score])]
    it = with_dets if frames is None else frames
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"track ({tracker})", unit="frame")
    last = 0
    for f in it:
        if frames is None:  # the frames without detections since the last one with some
            for g in range(last + 1, f):
                if not mot.has_live_tracks:
                    mot.skip_idle_frames(f - g)
                    break
                step(g, np.zeros(0, dtype=np.int64))
            last = f
        r = dets.rows(f)
        r = r[keep_score[r]]
        if len(r) or mot.has_live_tracks:
            step(int(f), r)
        else:
            mot.skip_idle_frames(1)
    if not out_f:
        return empty_mot()
    n = sum(len(x) for x in out_f)
    return MotData(np.concatenate(out_f).astype(np.int64), np.concatenate(out_id).astype(np.int64),
                   np.concatenate(out_box), np.concatenate(out_conf), np.full(n, -1, dtype=np.int64),
                   np.full(n, -1.0))
