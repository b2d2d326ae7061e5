"""The static safety map over a video: refreshed every N frames, carried between refreshes through the camera's
homography, and smoothed over time so that ranks do not flicker.

Smoothing is cautious: at each refresh the score and confidence are an exponential average of the new map and
the previous one (carried into the new frame), and so is a float "rank level"; the rank given is the lower of
the new map's rank and the rounded level. A pixel thus becomes less safe at once but safer only once several
refreshes agree, which removes the rank flicker that matters for landing (a patch briefly called safe).
Ground that comes into view between refreshes is unknown (rank 255, score 0) until the next refresh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safeland.dynamic.egomotion import CameraMotion, warp_map
from safeland.errors import SafelandError
from safeland.types import IGNORE, SafetyMap


@dataclass
class _Kept:
    """The smoothed map as made at a refresh, in that frame's map grid."""

    score: np.ndarray
    level: np.ndarray  # float rank level (NaN = unknown)
    ranks: np.ndarray
    confidence: np.ndarray
    H_ref_to_frame: np.ndarray  # the camera's reference -> the refresh frame (map grid pixels)
    reference_index: int
    frame_index: int


class StaticMapCarrier:
    """Keeps the static map of the current frame.

    Args:
        every: refresh the map from the model every `every` frames (1 = every frame).
        smoothing: weight of the past in the exponential average, in [0, 1) (0 = no smoothing).
    """

    def __init__(self, every: int = 10, smoothing: float = 0.5):
        if not (isinstance(every, (int, np.integer)) and every >= 1):
            raise SafelandError(f"static map refresh: every must be an integer >= 1 frames, got {every!r}")
        if not (0.0 <= float(smoothing) < 1.0):
            raise SafelandError(f"static map smoothing must be in [0, 1), got {smoothing!r}")
        self.every, self.smoothing = int(every), float(smoothing)
        self._kept: _Kept | None = None

    def due(self, frame_index: int) -> bool:
        """Whether the schedule alone refreshes this frame (no map yet, or `every` frames since the last refresh):
        known before the frame's camera motion is (`needs_refresh` also refreshes on a lost reference)."""
        k = self._kept
        return k is None or frame_index - k.frame_index >= self.every

    def needs_refresh(self, motion: CameraMotion) -> bool:
        """Whether the model must run on this frame: every N frames, and whenever the map cannot be carried
        (no map yet, or the camera lost its reference since the last refresh)."""
        k = self._kept
        return (k is None or k.reference_index != motion.reference_index
                or motion.frame_index - k.frame_index >= self.every)

    def refresh(self, new: SafetyMap, motion: CameraMotion, H_ref_to_cur: np.ndarray) -> SafetyMap:
        """Take the model's new map of this frame (map grid) and return the smoothed map."""
        ranks = np.asarray(new.ranks if new.ranks is not None else np.full(new.shape, IGNORE, np.uint8), np.uint8)
        known = ranks != IGNORE
        level = np.where(known, ranks.astype(np.float32), np.nan).astype(np.float32)
        score = np.asarray(new.score, np.float32)
        conf = np.ones(new.shape, np.float32) if new.confidence is None else np.asarray(new.confidence, np.float32)
        old = self._carried(motion, H_ref_to_cur, new.shape) if self.smoothing > 0 else None
        if old is not None:
            a = self.smoothing
            seen = np.isfinite(old.level) & known  # both maps know the pixel
            score = np.where(seen, (1 - a) * score + a * old.score, score).astype(np.float32)
            conf = np.where(seen, (1 - a) * conf + a * old.confidence, conf).astype(np.float32)
            level = np.where(seen, (1 - a) * level + a * old.level, level).astype(np.float32)
            smoothed = np.floor(np.nan_to_num(level, nan=0.0) + 0.5).astype(np.uint8)
            ranks = np.where(known, np.minimum(ranks, smoothed), IGNORE).astype(np.uint8)
        self._kept = _Kept(score=score, level=level, ranks=ranks, confidence=conf, H_ref_to_frame=H_ref_to_cur.copy(),
                           reference_index=motion.reference_index, frame_index=motion.frame_index)
        return SafetyMap(score=score, ranks=ranks, confidence=conf, levels=5)

    def carry(self, motion: CameraMotion, H_ref_to_cur: np.ndarray, shape: tuple[int, int]) -> SafetyMap:
        """The last refreshed map carried into this frame (call only when `needs_refresh` is False)."""
        k = self._carried(motion, H_ref_to_cur, shape, with_level=False)
        if k is None:
            raise SafelandError("the static map cannot be carried into this frame; refresh it first")
        return SafetyMap(score=k.score, ranks=k.ranks, confidence=k.confidence, levels=5)

    def _carried(self, motion: CameraMotion, H_ref_to_cur: np.ndarray, shape, with_level: bool = True) -> _Kept | None:
        """The kept map warped into this frame; `with_level=False` skips the rank level (only a refresh's
        smoothing reads it), one warp of four."""
        k = self._kept
        if k is None or k.reference_index != motion.reference_index:
            return None
        H = H_ref_to_cur @ np.linalg.inv(k.H_ref_to_frame)  # refresh frame -> this frame (map grid)
        if np.allclose(H, np.eye(3), atol=1e-9) and tuple(shape) == k.score.shape:
            return k
        nan = float("nan")
        score = warp_map(k.score, H, shape, nodata=nan)
        unknown = ~np.isfinite(score)
        return _Kept(score=np.where(unknown, 0.0, score).astype(np.float32),
                     level=warp_map(k.level, H, shape, nodata=nan) if with_level else None,
                     ranks=warp_map(k.ranks, H, shape, nodata=IGNORE),
                     confidence=np.nan_to_num(warp_map(k.confidence, H, shape, nodata=0.0), nan=0.0).astype(np.float32),
                     H_ref_to_frame=H_ref_to_cur, reference_index=k.reference_index, frame_index=k.frame_index)
