"""Warping helpers of the ego-motion package: map points, boxes and dense maps through a homography, boxes to
masks, input checks, and the scaling of homographies between resolutions.

Conventions: pixel (x, y) = (column, row) with integer coordinates at pixel centres (OpenCV's).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from safeland.errors import SafelandError

__all__ = ["map_points", "map_boxes", "boxes_to_mask", "warp_map", "corner_error_px", "random_homography"]


def _to_gray(frame: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.dtype != np.uint8:
        raise SafelandError(f"{name} must be a uint8 image (H, W) or (H, W, 3), got dtype {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 3:
        return cv2.cvtColor(arr, cv2.COLOR_RGB2GRAY)
    if arr.ndim == 3 and arr.shape[2] == 1:
        return np.ascontiguousarray(arr[..., 0])
    if arr.ndim == 2:
        return np.ascontiguousarray(arr)
    raise SafelandError(f"{name} must be a gray (H, W) or RGB (H, W, 3) image, got shape {arr.shape}")


def _check_mask(mask: np.ndarray | None, shape: tuple[int, int], name: str) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.shape != shape:
        raise SafelandError(f"{name} has shape {m.shape} but the frame is {shape}; pass one (H, W) bool mask "
                            "per frame, True where objects move")
    return m.astype(bool)


def _check_h(H: np.ndarray, name: str) -> np.ndarray:
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3) or not np.isfinite(H).all() or abs(H[2, 2]) < 1e-12:
        raise SafelandError(f"{name} must be a finite 3x3 homography with H[2,2] != 0, got shape {H.shape}")
    return H / H[2, 2]


def _scale_homography(H: np.ndarray, sx: float, sy: float | None = None, centre: bool = True) -> np.ndarray:
    """H in input pixels from H in pixels of a copy resized by factors (sx, sy).

    cv2.resize maps input pixel x to x_s = sx (x + 0.5) - 0.5 (pixel-centre rule), i.e. x_s = S x with S
    below; then H_input = S^-1 H_s S. Ignoring the half-pixel term would bias every estimate by ~0.25 px.
    cv2.pyrDown instead keeps even pixels (x_s = x / 2): pass centre=False.
    """
    sy = sx if sy is None else sy
    ox, oy = (0.5 * sx - 0.5, 0.5 * sy - 0.5) if centre else (0.0, 0.0)
    S = np.array([[sx, 0, ox], [0, sy, oy], [0, 0, 1]], dtype=np.float64)
    Hin = np.linalg.inv(S) @ H @ S
    return Hin / Hin[2, 2]


def _to_scaled(H: np.ndarray, sx: float, sy: float | None = None, centre: bool = True) -> np.ndarray:
    """Inverse of `_scale_homography`: H in pixels of a copy resized by factors (sx, sy)."""
    sy = sx if sy is None else sy
    ox, oy = (0.5 * sx - 0.5, 0.5 * sy - 0.5) if centre else (0.0, 0.0)
    S = np.array([[sx, 0, ox], [0, sy, oy], [0, 0, 1]], dtype=np.float64)
    Hs = S @ H @ np.linalg.inv(S)
    return Hs / Hs[2, 2]


def map_points(H: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map pixel points through a homography.

    Args:
        H: (3, 3) homography from the points' frame to the target frame.
        pts: (N, 2) points (x, y) in pixels, any real dtype; N may be 0.

    Returns:
        (N, 2) float64 mapped points; rows that map to infinity (w ~ 0, beyond the horizon) are NaN.
    """
    H = _check_h(H, "H")
    p = np.asarray(pts, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise SafelandError(f"points must be an (N, 2) array of (x, y) pixels, got shape {p.shape}")
    hom = p @ H[:, :2].T + H[:, 2]
    w = hom[:, 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = hom[:, :2] / w
    out[np.abs(w[:, 0]) < 1e-12] = np.nan
    return out


def map_boxes(H: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
    """Map axis-aligned boxes through H; each result is the bounding box of the 4 warped corners.

    Args:
        H: (3, 3) homography.
        xyxy: (N, 4) boxes (x1, y1, x2, y2) in pixels with x1 <= x2, y1 <= y2.

    Returns:
        (N, 4) float64 boxes (x1, y1, x2, y2) in the target frame (NaN where a corner maps to infinity).
    """
    b = np.asarray(xyxy, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 4:
        raise SafelandError(f"boxes must be an (N, 4) array of (x1, y1, x2, y2) pixels, got shape {b.shape}")
    if len(b) and ((b[:, 2] < b[:, 0]) | (b[:, 3] < b[:, 1])).any():
        raise SafelandError("boxes must satisfy x1 <= x2 and y1 <= y2 (xyxy order)")
    corners = np.stack([b[:, [0, 1]], b[:, [2, 1]], b[:, [2, 3]], b[:, [0, 3]]], axis=1)  # (N, 4, 2)
    m = map_points(H, corners.reshape(-1, 2)).reshape(-1, 4, 2)
    return np.concatenate([m.min(axis=1), m.max(axis=1)], axis=1)


def boxes_to_mask(xyxy: np.ndarray, shape: tuple[int, int], pad_px: float = 0.0) -> np.ndarray:
    """Rasterise boxes (e.g. detections of moving objects) into an exclusion mask.

    Args:
        xyxy: (N, 4) boxes (x1, y1, x2, y2) in pixels; parts outside the frame are clipped.
        shape: (H, W) of the frame.
        pad_px: margin added on every side (covers detector jitter and shadows), >= 0.

    Returns:
        (H, W) bool mask, True inside any padded box (pixel centres within [x1 - pad, x2 + pad]).
    """
    if len(shape) < 2 or shape[0] <= 0 or shape[1] <= 0:
        raise SafelandError(f"mask shape must be (H, W) with positive sizes, got {shape}")
    if pad_px < 0 or not math.isfinite(pad_px):
        raise SafelandError(f"pad_px must be a finite number >= 0, got {pad_px}")
    h, w = int(shape[0]), int(shape[1])
    b = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4) if np.size(xyxy) else np.zeros((0, 4))
    if not np.isfinite(b).all():
        raise SafelandError("boxes contain NaN or infinite coordinates")
    mask = np.zeros((h, w), dtype=bool)
    for x1, y1, x2, y2 in b:
        c0 = max(0, math.ceil(min(x1, x2) - pad_px))
        c1 = min(w - 1, math.floor(max(x1, x2) + pad_px))
        r0 = max(0, math.ceil(min(y1, y2) - pad_px))
        r1 = min(h - 1, math.floor(max(y1, y2) + pad_px))
        if c0 <= c1 and r0 <= r1:
            mask[r0:r1 + 1, c0:c1 + 1] = True
    return mask


def warp_map(map_: np.ndarray, H: np.ndarray, out_shape: tuple[int, int], nodata: float = 0,
             interpolation: str = "auto") -> np.ndarray:
    """Warp a dense map from frame A into frame B, given H mapping A pixels to B pixels.

    Args:
        map_: (H, W) or (H, W, C) array in frame A (any numeric or bool dtype).
        H: (3, 3) homography A -> B.
        out_shape: (H_out, W_out) of frame B.
        nodata: value for pixels of B that A does not cover (e.g. 255 = unknown rank, 0.0 or NaN for scores).
        interpolation: "nearest" (labels, ranks), "bilinear" (scores, images) or "auto": nearest for
            integer and bool maps, bilinear for floating maps.

    Returns:
        Array of shape out_shape (+ (C,)) with map_'s dtype.
    """
    H = _check_h(H, "H")
    m = np.asarray(map_)
    if m.ndim not in (2, 3) or m.shape[0] == 0 or m.shape[1] == 0:
        raise SafelandError(f"the map must be a non-empty (H, W) or (H, W, C) array, got shape {m.shape}")
    if len(out_shape) < 2 or out_shape[0] <= 0 or out_shape[1] <= 0:
        raise SafelandError(f"out_shape must be (H, W) with positive sizes, got {out_shape}")
    if interpolation == "auto":
        interpolation = "bilinear" if np.issubdtype(m.dtype, np.floating) else "nearest"
    flags = {"nearest": cv2.INTER_NEAREST, "bilinear": cv2.INTER_LINEAR}.get(interpolation)
    if flags is None:
        raise SafelandError(f"interpolation must be 'auto', 'nearest' or 'bilinear', got {interpolation!r}")
    dtype = m.dtype
    # OpenCV warps only these depths; others go through float64, exact for integers below 2**53.
    work = m if dtype in (np.uint8, np.uint16, np.int16, np.float32, np.float64) else m.astype(np.float64)
    chans = [work] if work.ndim == 2 else [work[..., c] for c in range(work.shape[2])]
    size = (int(out_shape[1]), int(out_shape[0]))
    out = [cv2.warpPerspective(np.ascontiguousarray(c), H, size, flags=flags, borderMode=cv2.BORDER_CONSTANT,
                               borderValue=float(nodata)) for c in chans]
    res = out[0] if m.ndim == 2 else np.stack(out, axis=2)
    if res.dtype != dtype:
        res = np.rint(res).astype(dtype) if not np.issubdtype(dtype, np.floating) and dtype != bool else \
            res.astype(dtype)
    return res


def corner_error_px(H_est: np.ndarray, H_true: np.ndarray, shape: tuple[int, int]) -> float:
    """Mean distance (px) between the 4 frame corners mapped by H_est and by H_true (frame size `shape`)."""
    h, w = shape[:2]
    c = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float64)
    return float(np.linalg.norm(map_points(H_est, c) - map_points(H_true, c), axis=1).mean())


def random_homography(shape: tuple[int, int], rng: np.random.Generator, max_shift_frac: float = 0.1,
                      max_rot_deg: float = 10.0, scale_range: tuple[float, float] = (0.9, 1.1),
                      max_persp: float = 0.05) -> np.ndarray:
    """A random plausible inter-frame homography for a frame of `shape` (H, W), for tests and benchmarks.

    Rotation about the frame centre by U(-max_rot_deg, max_rot_deg), isotropic scale U(scale_range), a shift
    of up to max_shift_frac of the frame size on each axis, and a perspective term that changes the scale at
    the frame edges by up to +-max_persp (h31 = U(-1, 1) max_persp / (W/2), h32 likewise with H/2).

    Returns:
        (3, 3) float64 with H[2, 2] = 1, mapping pixels of the original frame into the warped one.
    """
    h, w = shape[:2]
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    a = math.radians(rng.uniform(-max_rot_deg, max_rot_deg))
    s = rng.uniform(*scale_range)
    tx, ty = rng.uniform(-max_shift_frac, max_shift_frac) * w, rng.uniform(-max_shift_frac, max_shift_frac) * h
    T0 = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1]], dtype=np.float64)
    P = np.array([[1, 0, 0], [0, 1, 0], [rng.uniform(-1, 1) * max_persp / (w / 2.0),
                                         rng.uniform(-1, 1) * max_persp / (h / 2.0), 1]])
    RS = np.array([[s * math.cos(a), -s * math.sin(a), 0], [s * math.sin(a), s * math.cos(a), 0], [0, 0, 1]])
    T1 = np.array([[1, 0, cx + tx], [0, 1, cy + ty], [0, 0, 1]], dtype=np.float64)
    H = T1 @ RS @ P @ T0
    return H / H[2, 2]
