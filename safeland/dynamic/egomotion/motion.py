"""Camera motion over a video: `EgoMotion` (the running state), the `CameraMotion` it returns per frame, and
`sequence_motion`, the one loop over a sequence of frames that `safeland track --cmc` and the benchmarks share
(`safeland.dynamic.video.VideoSafety` calls `EgoMotion.update` frame by frame)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Iterator

import numpy as np

from safeland.dynamic.egomotion.estimate import (DEFAULT_METHOD, METHODS, EstimatorConfig, HomographyInfo, estimate_homography,
                                        prepare_frame)
from safeland.dynamic.egomotion.geometry import _check_mask, _to_gray, boxes_to_mask
from safeland.errors import SafelandError

__all__ = ["CameraMotion", "EgoMotion", "sequence_motion"]


@dataclass(frozen=True)
class CameraMotion:
    """The camera motion at one frame of a video, as `EgoMotion.update` returns it.

    Attributes:
        frame_index: 0-based index of this frame in the video.
        H_prev_to_cur: (3, 3) float64, previous frame's pixels -> this frame's; the identity where the motion
            is unknown (the first frame, or an unreliable estimate).
        H_ref_to_cur: (3, 3) float64, the reference frame's pixels -> this frame's.
        reference_index: index of the reference frame (this frame's own after a reset).
        reliable: whether H_prev_to_cur was estimated and can be trusted. False on the first frame and where
            the estimate failed; then this frame is the new reference, and tracks or maps from before it are
            not aligned with it.
        info: the estimator's report (`info.reason` says why an estimate is unreliable); None for a motion
            built from known homographies (e.g. a simulator's).
    """

    frame_index: int
    H_prev_to_cur: np.ndarray
    H_ref_to_cur: np.ndarray
    reference_index: int
    reliable: bool
    info: HomographyInfo | None = None

    @property
    def is_new_reference(self) -> bool:
        """Whether this frame started a new reference (first frame or reset)."""
        return self.reference_index == self.frame_index


@dataclass
class EgoMotion:
    """Frame-to-frame and frame-to-reference camera motion over a video.

    Policy:
    - The first frame becomes the reference; `update` returns a `CameraMotion` with the identity and
      reliable=False, reason "first frame (new reference)".
    - Each next frame is matched against the previous one, using the previous H_prev_to_cur as the prior
      (the camera moves smoothly); if that estimate is unreliable it is retried once without the prior.
    - Reliable: H_ref_to_cur = H_prev_to_cur @ H_ref_to_prev.
    - Unreliable (blank or texture-less frame, too few inliers, implausible motion): the frame-to-frame
      motion is unknown, so `update` returns the identity with reliable=False, the current frame becomes the
      new reference (H_ref_to_cur = I, reference_index = this frame, `resets` += 1) and the prior is dropped.
      Consumers should then treat tracks/maps from before as not aligned.

    Attributes:
        method: estimator method (see `METHODS`).
        config: estimator tuning.
        H_ref_to_cur: (3, 3) map from the reference frame to the latest frame (as in the last `CameraMotion`).
        frame_index: index of the latest frame (0-based; -1 before the first).
        reference_index: index of the current reference frame.
        resets: number of resets after the first frame.
    """

    method: str = DEFAULT_METHOD
    config: EstimatorConfig = field(default_factory=EstimatorConfig)
    H_ref_to_cur: np.ndarray = field(default_factory=lambda: np.eye(3))
    frame_index: int = -1
    reference_index: int = 0
    resets: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise SafelandError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        self._prev: np.ndarray | None = None
        self._prev_mask: np.ndarray | None = None
        self._prior: np.ndarray | None = None
        self._prepared = None

    def prepare(self) -> None:
        """Do the previous frame's share of the next estimate now (`estimate.prepare_frame`), e.g. in a worker
        thread while the next frame's detector runs; `update` then uses it and gives the same motion. Call it
        between updates, not during one."""
        if self._prev is not None and self.method in ("ncc", "hybrid"):
            self._prepared = prepare_frame(self._prev, self._prev_mask, self.config)

    def reset(self) -> None:
        """Forget all frames: the next `update` starts a new reference."""
        self._prev = self._prev_mask = self._prior = self._prepared = None
        self.H_ref_to_cur = np.eye(3)
        self.frame_index = -1
        self.reference_index = 0
        self.resets = 0

    def update(self, frame: np.ndarray, mask: np.ndarray | None = None) -> CameraMotion:
        """Add the next frame.

        Args:
            frame: uint8 RGB (H, W, 3) or gray (H, W), the same size as the previous frames.
            mask: (H, W) bool, True on this frame's moving objects.

        Returns:
            The `CameraMotion` of this frame; see the class policy for the first and unreliable frames.
        """
        gray = _to_gray(frame, "frame")
        m = _check_mask(mask, gray.shape, "mask")
        self.frame_index += 1
        if self._prev is None:
            self._start_reference(gray, m)
            return self._motion(np.eye(3), HomographyInfo(method=self.method, reason="first frame (new reference)"))
        if gray.shape != self._prev.shape:
            raise SafelandError(f"frame {self.frame_index} is {gray.shape[1]}x{gray.shape[0]} but earlier frames "
                                f"are {self._prev.shape[1]}x{self._prev.shape[0]}; call reset() between videos")
        prep, self._prepared = self._prepared, None
        H, info = estimate_homography(self._prev, gray, self._prev_mask, self.method, self._prior, m, self.config,
                                      prep)
        if not info.reliable and self._prior is not None:
            H2, info2 = estimate_homography(self._prev, gray, self._prev_mask, self.method, None, m, self.config,
                                            prep)
            info2.time_s += info.time_s
            H, info = H2, info2
        if not info.reliable:
            self.resets += 1
            self._start_reference(gray, m)
            return self._motion(np.eye(3), info)
        self.H_ref_to_cur = H @ self.H_ref_to_cur
        self.H_ref_to_cur /= self.H_ref_to_cur[2, 2]
        self._prior = H if self.method in ("ncc", "hybrid") else None
        self._prev, self._prev_mask = gray, m
        return self._motion(H, info)

    def _motion(self, H_prev_to_cur: np.ndarray, info: HomographyInfo) -> CameraMotion:
        return CameraMotion(frame_index=self.frame_index, H_prev_to_cur=np.array(H_prev_to_cur, dtype=np.float64),
                            H_ref_to_cur=self.H_ref_to_cur.copy(), reference_index=self.reference_index,
                            reliable=bool(info.reliable), info=info)

    def _start_reference(self, gray: np.ndarray, m: np.ndarray | None) -> None:
        self._prev, self._prev_mask, self._prior = gray, m, None
        self.H_ref_to_cur = np.eye(3)
        self.reference_index = self.frame_index


def sequence_motion(frames: Iterable[np.ndarray], mover_boxes: Iterable[np.ndarray] | None = None,
                    method: str = DEFAULT_METHOD, pad_px: float = 4.0,
                    config: EstimatorConfig | None = None) -> Iterator[CameraMotion]:
    """The camera motion over a sequence of frames: one `CameraMotion` per frame, in order (lazily, so frames
    may be read one at a time). The one loop behind `safeland track --cmc`; `EgoMotion` policy.

    Args:
        frames: uint8 RGB (H, W, 3) or gray (H, W) frames of one size.
        mover_boxes: per frame, (N, 4) xyxy boxes of moving objects (e.g. detections) to keep out of the
            estimate, each padded by `pad_px` (detector jitter, shadows); None = nothing masked.
        method: estimator method (see `METHODS`).
        pad_px: margin around each mover box, >= 0.
        config: estimator tuning (`EstimatorConfig()` by default).

    Yields:
        `CameraMotion` of each frame (the first is the reference; `reliable` says which H_prev_to_cur to use).
    """
    ego = EgoMotion(method=method, config=config or EstimatorConfig())
    boxes_iter = iter(mover_boxes) if mover_boxes is not None else None
    for frame in frames:
        mask = None
        if boxes_iter is not None:
            b = next(boxes_iter, None)
            if b is None:
                raise SafelandError("mover_boxes has fewer entries than frames; pass one (N, 4) array per frame")
            if len(b):
                mask = boxes_to_mask(b, np.shape(frame)[:2], pad_px=pad_px)
        yield ego.update(frame, mask=mask)
