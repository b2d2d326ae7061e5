"""The detector on every N-th frame only (`VideoSafety(detect_every=N)`): what the frames in between see.

The detector is the costliest stage of the video chain (about half of its CPU on a 2-core machine), and at video
rate agents move little from one frame to the next, so real-time trackers commonly run the detector on every
N-th frame and carry the tracks in between (NVIDIA DeepStream's `interval`, for one). Here:

- The tracker runs on detection frames only, so its Kalman model steps once per detection, and it is given the
  camera motion composed over the frames since the last detection.
- A frame in between gets the last detection frame's detections and tracks carried into it: moved with the
  camera (the homography since that frame), and each tracked agent also by its own velocity, taken from its
  centre in the camera's reference frame at its last two detection frames.
- `VideoSafety` detects on a frame whatever the schedule when nothing can be carried (the first frame, a new
  camera reference), when the camera motion is unreliable, and on the frames the forecaster samples, so
  forecasts always start from detections.
"""

from __future__ import annotations

import numpy as np

from safeland.dynamic.egomotion import CameraMotion, map_points
from safeland.dynamic.track import Tracks
from safeland.dynamic.track.cmc import warp_box_xyxy


class DetectionCarrier:
    """Carries the last detection frame's detections and tracks into the frames that skip the detector."""

    def __init__(self) -> None:
        self.frame: int | None = None  # index of the last detection frame
        self.reference: int | None = None  # camera reference of that frame
        self.H_since = np.eye(3)  # last detection frame's pixels -> the latest frame's
        self._dets = None
        self._tracks: Tracks | None = None
        self._seen: dict[int, list[tuple[int, np.ndarray]]] = {}  # id -> last two (frame, centre in reference px)

    def detected(self, k: int, dets, tracks: Tracks, motion: CameraMotion) -> None:
        """Record detection frame `k`: its detections, tracks and camera motion."""
        if motion.reference_index != self.reference:
            self._seen.clear()  # positions in a lost reference cannot give velocities
        self.frame, self.reference, self.H_since = k, motion.reference_index, np.eye(3)
        self._dets, self._tracks = dets, tracks
        centres = _centres(tracks.boxes_xyxy)
        in_ref = map_points(np.linalg.inv(motion.H_ref_to_cur), centres) if len(centres) else centres
        alive = set(int(i) for i in tracks.ids)
        self._seen = {i: v for i, v in self._seen.items() if i in alive}
        for i, c in zip(tracks.ids, in_ref):
            self._seen[int(i)] = (self._seen.get(int(i), []) + [(k, c)])[-2:]

    def advance(self, motion: CameraMotion) -> None:
        """Follow the camera through a frame without detection (call once per such frame)."""
        self.H_since = motion.H_prev_to_cur @ self.H_since

    def carried(self, k: int, motion: CameraMotion):
        """(detections, tracks) of frame `k`, carried from the last detection frame (after `advance`)."""
        import supervision as sv

        dets, tracks = self._dets, self._tracks
        last = np.asarray(dets.xyxy, np.float64).reshape(-1, 4)
        boxes = np.array([warp_box_xyxy(self.H_since, b)[:4] for b in last]) if len(dets) else np.zeros((0, 4))
        beyond = ~np.isfinite(boxes).all(axis=1)  # mapped beyond the horizon of the homography: left where it was
        boxes[beyond] = last[beyond]
        track_boxes = boxes[tracks.det_index].copy() if len(tracks) else np.zeros((0, 4))
        for row, i in enumerate(tracks.ids):
            seen = self._seen.get(int(i), [])
            if len(seen) < 2:
                continue
            (f0, c0), (f1, c1) = seen
            ahead = c1 + (c1 - c0) * (k - f1) / (f1 - f0)  # constant velocity in the reference frame
            there = map_points(motion.H_ref_to_cur, ahead[None])[0]
            if np.isfinite(there).all():
                track_boxes[row] += np.tile(there - _centres(track_boxes[row:row + 1])[0], 2)
        if len(tracks):
            boxes[tracks.det_index] = track_boxes
        out = sv.Detections(xyxy=boxes.astype(np.float32), confidence=dets.confidence, class_id=dets.class_id,
                            data=dict(dets.data)) if len(dets) else sv.Detections.empty()
        return out, Tracks(track_boxes, tracks.ids.copy(), tracks.scores.copy(), tracks.class_ids.copy(),
                           tracks.det_index.copy())


def _centres(boxes) -> np.ndarray:
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    return 0.5 * (b[:, :2] + b[:, 2:])
