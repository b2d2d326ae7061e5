"""Camera ego-motion between video frames as a plane-induced homography (thesis Ch. 5, Eq. 5.6).

Over (nearly) flat ground, two views of a moving UAV camera are related by
H = R + t n^T / d (Eq. 5.6): pixel x_a of frame A maps to x_b ~ H x_a in frame B. This module estimates H
from image correspondences on the static background, keeps a running frame-to-reference transform for
video, and warps points, boxes and dense maps (safety maps) between frames.

Methods (`estimate_homography(..., method=...)`):
- ``"ncc"`` (default): the thesis' patch normalised-cross-correlation pyramid. Textured patches are
  sampled away from masked movers, matched with ``cv2.matchTemplate(TM_CCOEFF_NORMED)`` coarse-to-fine over
  a 3-level pyramid with a +-10 px search per level around the location predicted by the current estimate
  (the prior H, or the coarser level's H), then fitted by DLT + RANSAC (``cv2.findHomography``).
- ``"orb"``, ``"sift"``: OpenCV keypoints, ratio-test matching and RANSAC.
- ``"hybrid"``: ``"ncc"``; where that is unreliable, ORB supplies the initial guess and NCC is rerun
  around it (ORB's own estimate is kept if the NCC rerun still fails). Costs the ORB time only on the
  frames that need it (large or fast motion beyond the coarse NCC search).

Conventions: pixel (x, y) = (column, row) with integer coordinates at pixel centres (OpenCV's). All
methods work on a copy downscaled to at most ``work_width_px`` columns and scale H back to input pixels
exactly (``geometry._scale_homography``); ``docs/egomotion.md`` reports what this costs in accuracy.

Modules:
- `estimate`: `estimate_homography(frame_a, frame_b, ...) -> (H, HomographyInfo)`, `EstimatorConfig`, `METHODS`.
- `motion`: `EgoMotion.update(frame, mask) -> CameraMotion` (previous-to-current and reference-to-current
  homographies, reference index, reliable), and `sequence_motion(frames, mover_boxes)`, the one loop over a
  sequence of frames.
- `geometry`: `map_points`, `map_boxes`, `boxes_to_mask`, `warp_map`, `corner_error_px`, `random_homography`.

May import: the base modules only (the first stage of the video chain).
"""

from safeland.dynamic.egomotion.estimate import (DEFAULT_METHOD, METHODS, EstimatorConfig, HomographyInfo,
                                         estimate_homography)
from safeland.dynamic.egomotion.geometry import (boxes_to_mask, corner_error_px, map_boxes, map_points, random_homography,
                                         warp_map)
from safeland.dynamic.egomotion.motion import CameraMotion, EgoMotion, sequence_motion

__all__ = [
    "METHODS", "DEFAULT_METHOD", "HomographyInfo", "EstimatorConfig", "estimate_homography",
    "CameraMotion", "EgoMotion", "sequence_motion",
    "map_points", "map_boxes", "boxes_to_mask", "warp_map", "corner_error_px", "random_homography",
]
