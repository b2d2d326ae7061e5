"""Camera-motion compensation (CMC) of tracklet states: map them from the previous to the current frame.

Box centres are mapped exactly through the homography H (previous-frame pixels -> current-frame pixels);
sizes, velocities and covariances through H's Jacobian at the box centre (a first-order, per-box affine
approximation: x-sizes scale by the norm of the Jacobian's first column, y-sizes by the norm of its second).
OC-SORT's observation history (last observations, direction vector, frozen ORU state) is mapped too, so its
observation-centric steps compare like with like. The tracklets' internals are reached only through
`safeland.dynamic.track.trackers_adapter`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safeland.errors import SafelandError
from safeland.dynamic.track import trackers_adapter as adapter

__all__ = ["check_homography", "follow_unproven_tracklets", "homography_jacobian", "unwarped_boxes", "warp_box_xyxy",
           "warp_tracklets"]


def check_homography(h: Any, name: str = "homography") -> np.ndarray:
    """H as float64 (3, 3), or a SafelandError naming `name` when it cannot map a frame."""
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


def warp_box_xyxy(h: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Map one xyxy box the way tracklet states are mapped: centre through H, width/height by the norms of
    H's Jacobian columns there (`homography_jacobian`). Non-finite boxes come back unchanged."""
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
    h = check_homography(homography)

    def map_direction(d: np.ndarray, box: np.ndarray) -> np.ndarray | None:
        _, jac = homography_jacobian(h, (box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
        d = jac @ d
        n = float(np.linalg.norm(d))
        return d / n if n > 1e-12 else None

    done = 0
    for trk in tracklets:
        kind = adapter.state_kind(trk)
        if kind is None:
            continue
        adapter.set_kalman_state(trk, *_warp_state(h, kind, *adapter.kalman_state(trk)))
        done += 1
        adapter.map_ocsort_history(trk, lambda x, p, kind=kind: _warp_state(h, kind, x, p),
                                   lambda box: warp_box_xyxy(h, box), map_direction)
    return done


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


def unwarped_boxes(tracklets: list[Any]) -> dict[int, np.ndarray]:
    """The state boxes of the never-matched tracklets, by id(), taken before `warp_tracklets` (for
    `follow_unproven_tracklets`)."""
    return {id(t): adapter.state_box(t) for t in tracklets if adapter.never_matched(t)}


def follow_unproven_tracklets(tracklets: list[Any], before: dict[int, np.ndarray], detections_xyxy: np.ndarray) -> int:
    """For tracklets never matched since they were started, keep the better of two motion hypotheses.

    A tracklet seen once has no velocity yet, and CMC (`warp_tracklets`) then predicts it where the ground
    under it goes. That is right for an agent standing or walking on the ground, and wrong for one the camera
    follows, which stays nearly still in the image while the ground races past. For each such tracklet whose
    warped box overlaps no current detection while its unwarped box (`before`, its box before the warp, see
    `unwarped_boxes`) overlaps one, this moves the state to the unwarped box with the matching velocity
    (moving with the camera), so that the next frames' warps predict it right too.

    Returns:
        The number of tracklets moved to the follow hypothesis.
    """
    if not len(detections_xyxy):
        return 0
    moved = 0
    for trk in tracklets:
        if id(trk) not in before or not adapter.never_matched(trk):
            continue
        kind = adapter.state_kind(trk)
        if kind is None:
            continue
        unwarped, warped = before[id(trk)], adapter.state_box(trk)
        # only where the ground hypothesis cannot be matched at all: a shaking camera (whose motion does not
        # persist) leaves the warped box overlapping, and keeps the usual CMC
        iou_warped, iou_unwarped = adapter.box_iou(np.stack([warped, unwarped]), detections_xyxy).max(axis=1)
        if iou_warped > 0 or iou_unwarped == 0:
            continue
        d = 0.5 * (unwarped[:2] + unwarped[2:4]) - 0.5 * (warped[:2] + warped[2:4])
        adapter.set_kalman_state(trk, _move_centre(kind, adapter.kalman_state(trk)[0], d))
        moved += 1
    return moved
