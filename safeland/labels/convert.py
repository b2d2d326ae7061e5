"""Class masks -> safety ranks / scores, and the safety margins of Ch. 3 and Ch. 4.

Conversion is one table look-up per pixel: id masks index a 256-entry table (larger for 16-bit masks),
colour masks are packed to r<<16|g<<8|b and index a 2**24-entry table (16 MB, built once per map).
"""

from __future__ import annotations

import math
import os

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.labels.labelmap import UNKNOWN, LabelMap, get_label_map
from safeland.labels.scales import GRADE_SCORES, UNSAFE_RANK
from safeland.types import IGNORE

_BAND_ROWS = 64
_SOURCE_HINT = "pass the right --label-map or add those values to your map (or list them under 'ignore')"


def _where(source) -> str:
    return f"{source}: " if source else ""


def _as_mask(mask: np.ndarray, source) -> np.ndarray:
    """Normalise a mask to (H, W) integer ids or (H, W, 3) uint8 colours."""
    m = np.asarray(mask)
    if m.ndim == 3 and m.shape[2] == 1:
        m = m[..., 0]
    if m.ndim == 3 and m.shape[2] == 4:  # RGBA label images: alpha carries no class information
        m = m[..., :3]
    if m.ndim == 2:
        if m.dtype.kind == "f":
            if not np.all(np.isfinite(m)) or not np.all(m == np.round(m)):
                raise SafelandError(f"{_where(source)}a class-id mask must hold whole numbers, got fractional values")
            m = m.astype(np.int64)
        elif m.dtype.kind not in "iub":
            raise SafelandError(f"{_where(source)}unsupported mask dtype {m.dtype}; use integer class ids")
        return m
    if m.ndim == 3 and m.shape[2] == 3:
        if m.dtype != np.uint8:
            if m.dtype.kind not in "iu" or m.min() < 0 or m.max() > 255:
                raise SafelandError(f"{_where(source)}a colour mask must be 8-bit RGB, got dtype {m.dtype}")
            m = m.astype(np.uint8)
        return m
    raise SafelandError(f"{_where(source)}a mask must be (H, W) class ids or (H, W, 3) RGB colours, got shape {m.shape}")


def pack_rgb(mask_rgb: np.ndarray) -> np.ndarray:
    """uint8 (H, W, 3) colours -> int32 (H, W) codes r<<16 | g<<8 | b."""
    m = np.ascontiguousarray(mask_rgb, dtype=np.uint8)
    code = m[..., 0].astype(np.int32) << 16
    code |= m[..., 1].astype(np.int32) << 8
    code |= m[..., 2]
    return code


def _lookup_rgb(m: np.ndarray, lm: LabelMap, levels: int, source) -> np.ndarray:
    lut_r, lut_g, lut_b, table = lm.rgb_tables(levels)
    m = np.ascontiguousarray(m)
    out = np.empty(m.shape[:2], dtype=np.uint8)
    # Bands of 64 rows keep the intermediate uint16 planes in cache (~15 % faster on 1280x720).
    for y in range(0, m.shape[0], _BAND_ROWS):
        r, g, b = cv2.split(m[y:y + _BAND_ROWS])
        idx = cv2.add(cv2.add(cv2.LUT(r, lut_r), cv2.LUT(g, lut_g)), cv2.LUT(b, lut_b))
        np.take(table, idx, out=out[y:y + _BAND_ROWS])
    if cv2.countNonZero(cv2.compare(out, UNKNOWN, cv2.CMP_EQ)):
        bad = np.unique(pack_rgb(m)[out == UNKNOWN])
        shown = ", ".join(f"({c >> 16}, {(c >> 8) & 255}, {c & 255})" for c in bad[:10].tolist())
        more = f" and {len(bad) - 10} more" if len(bad) > 10 else ""
        raise SafelandError(f"{_where(source)}colour(s) {shown}{more} are not in label map '{lm.name}'; "
                            f"{_SOURCE_HINT}")
    return out


def _lookup(mask: np.ndarray, lm: LabelMap, levels: int, source) -> np.ndarray:
    m = _as_mask(mask, source)
    if m.size == 0:
        raise SafelandError(f"{_where(source)}the mask is empty (shape {m.shape}); check the file")
    if m.ndim == 3:
        return _lookup_rgb(m, lm, levels, source)
    if m.dtype == np.uint8:
        out = cv2.LUT(np.ascontiguousarray(m), lm.id_lut(levels, 256))
    else:
        lo, hi = (int(m.min()), int(m.max())) if m.size else (0, 0)
        if lo < 0:
            raise SafelandError(f"{_where(source)}mask holds negative class id {lo}; class ids are >= 0")
        size = max(256, max(c.id for c in lm.classes) + 1, max(lm.ignore, default=0) + 1)
        if hi < size:
            out = np.take(lm.id_lut(levels, size), m)
        else:  # ids beyond every defined id: unknown, reported below
            out = np.full(m.shape, UNKNOWN, dtype=np.uint8)
            inside = m < size
            out[inside] = np.take(lm.id_lut(levels, size), m[inside])
    if cv2.countNonZero(cv2.compare(out, UNKNOWN, cv2.CMP_EQ)):
        bad = np.unique(m[out == UNKNOWN])
        shown = ", ".join(str(v) for v in bad[:20].tolist())
        more = f" and {len(bad) - 20} more" if len(bad) > 20 else ""
        raise SafelandError(f"{_where(source)}class id(s) {shown}{more} are not in label map '{lm.name}'; "
                            f"{_SOURCE_HINT}")
    return out


def margin_px_from_m(margin_m: float | None, gsd_m: float | None, margin_px: float = 0) -> float:
    """Margin width in pixels from metres (needs the ground sampling distance `gsd_m`, metres/pixel)."""
    if margin_m is None:
        return float(margin_px)
    if not (isinstance(margin_m, (int, float)) and math.isfinite(margin_m) and margin_m >= 0):
        raise SafelandError(f"margin_m must be a non-negative number of metres, got {margin_m!r}")
    if gsd_m is None:
        raise SafelandError("a margin in metres needs the ground sampling distance: pass gsd_m")
    if not (isinstance(gsd_m, (int, float)) and math.isfinite(gsd_m) and gsd_m > 0):
        raise SafelandError(f"gsd_m must be a positive number of metres per pixel, got {gsd_m!r}")
    return float(margin_m) / float(gsd_m)


def _distance_to(hazard: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (pixels, float32 (H, W)) of every pixel to the nearest True pixel.

    OpenCV's DIST_MASK_PRECISE transform is exact (Felzenszwalb-Huttenlocher) and about 6x faster than
    scipy.ndimage.distance_transform_edt on a 1280x720 mask; the test suite checks the two agree.
    """
    return cv2.distanceTransform((~hazard).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def apply_unsafe_band(ranks: np.ndarray, margin_px: float, band_value: int = UNSAFE_RANK,
                      hazard_value: int = 0) -> np.ndarray:
    """Ch. 4 margin: pixels within `margin_px` (Euclidean) of a very unsafe pixel become unsafe.

    Args:
        ranks: uint8 (H, W) ranks 0..4 with 255 ignored (or grades 0..2).
        margin_px: band width in pixels; 0 leaves the map unchanged.
        band_value: value given to the band (rank 1 = U). Pixels already at or below it keep their value.
        hazard_value: value whose neighbourhood is banded (rank 0 = VU).

    Returns:
        uint8 (H, W) copy; hazard pixels stay hazard, ignored (255) pixels stay ignored.
    """
    out = np.array(ranks, dtype=np.uint8, copy=True)
    if margin_px is None or margin_px <= 0:
        return out
    hazard = out == hazard_value
    if not hazard.any():
        return out
    dist = _distance_to(hazard)
    band = (dist <= margin_px) & (out != IGNORE) & (out > band_value)
    out[band] = band_value
    return out


def to_ranks(mask: np.ndarray, label_map, levels: int = 5, margin_px: float = 0, margin_m: float | None = None,
             gsd_m: float | None = None, source: str | os.PathLike | None = None) -> np.ndarray:
    """Class mask -> safety ranks (levels=5) or grades (levels=3).

    Args:
        mask: (H, W) integer class ids (uint8, uint16, int64, ...) or (H, W, 3|4) uint8 RGB(A) colours,
            or a path to a mask image (read with `safeland.io.read_label_image`).
        label_map: a LabelMap, a built-in name (see `LABEL_MAPS`) or the path of a map file.
        levels: 5 -> ranks 0 (VU) .. 4 (VS); 3 -> grades 0 (unsafe), 1 (moderate), 2 (safe).
        margin_px: Ch. 4 margin: pixels within this distance of a very unsafe (rank 0) pixel are set to
            unsafe (rank 1). With levels=3 the band gets grade 0 (the grade of rank U). 0 = no margin.
        margin_m, gsd_m: the margin in metres with the ground sampling distance in metres/pixel
            (overrides margin_px).
        source: file name used in error messages.

    Returns:
        uint8 (H, W): ranks/grades, 255 for ignored pixels.

    Raises:
        SafelandError: values in the mask that the map does not define (listed in the message).
    """
    if levels not in (3, 5):
        raise SafelandError(f"levels must be 5 (ordinal ranks) or 3 (continuous grades), got {levels!r}")
    if isinstance(mask, (str, os.PathLike)):
        from safeland.io import read_label_image
        source = source or mask
        mask = read_label_image(mask)
    lm = get_label_map(label_map)
    width_px = margin_px_from_m(margin_m, gsd_m, margin_px)
    if width_px < 0:
        raise SafelandError(f"margin_px must be >= 0 pixels, got {margin_px}")
    if width_px <= 0:
        return _lookup(mask, lm, levels, source)
    if levels == 5:
        return apply_unsafe_band(_lookup(mask, lm, 5, source), width_px)
    # 3 grades: the band is defined around very unsafe *ranks*, then takes grade 0 (unsafe).
    ranks = _lookup(mask, lm, 5, source)
    grades = _lookup(mask, lm, 3, source)
    hazard = ranks == 0
    if hazard.any():
        dist = _distance_to(hazard)
        grades = grades.copy()
        grades[(dist <= width_px) & (grades != IGNORE)] = 0
    return grades


def class_pixels(mask: np.ndarray, cls, source: str | os.PathLike | None = None) -> np.ndarray:
    """Where one class of a label map is in a class mask.

    Args:
        mask: (H, W) integer class ids or (H, W, 3|4) uint8 RGB(A) colours, as for `to_ranks`.
        cls: a `LabelClass` (e.g. `get_label_map("midair").by_name("water plane")`).
        source: file name used in error messages.

    Returns:
        bool (H, W): True on that class' pixels (its id in id masks, its colour in colour masks).
    """
    m = _as_mask(mask, source)
    if m.ndim == 2:
        return m == cls.id
    if cls.color is None:
        raise SafelandError(f"{_where(source)}class '{cls.name}' has no colour in its label map, so it cannot be "
                            "found in an RGB mask")
    r, g, b = cls.color
    return pack_rgb(m) == ((r << 16) | (g << 8) | b)


def gaussian_margin(scores: np.ndarray, valid: np.ndarray | None, sigma_px: float) -> np.ndarray:
    """Ch. 3 margin: blur the 3-level score map; only safe pixels (score 1) take the blurred value.

    Unsafe (0) and moderately safe (0.5) pixels keep their values, so the margin only lowers safe ground
    near unsafe or moderate structures. Ignored pixels (valid=False) do not take part in the blur
    (normalised convolution), so unknown regions neither lower nor raise their neighbours.

    Args:
        scores: float32 (H, W) in {0, 0.5, 1}.
        valid: bool (H, W), False for ignored pixels, or None when every pixel is valid.
        sigma_px: Gaussian standard deviation in pixels; 0 returns a copy.

    Returns:
        float32 (H, W) in [0, 1].
    """
    s = np.asarray(scores, dtype=np.float32)
    if sigma_px is None or sigma_px <= 0:
        return s.copy()
    ksize = 2 * int(math.ceil(3.0 * sigma_px)) + 1  # +-3 sigma covers 99.7 % of the kernel
    blur = lambda a: cv2.GaussianBlur(a, (ksize, ksize), sigmaX=float(sigma_px), sigmaY=float(sigma_px),  # noqa: E731
                                      borderType=cv2.BORDER_REFLECT)
    if valid is None or valid.all():
        soft = blur(s)
    else:
        w = valid.astype(np.float32)
        num = blur(s * w)
        den = blur(w)
        soft = np.where(den > 1e-6, num / np.maximum(den, 1e-6), s)
    safe = s >= 1.0
    out = s.copy()
    out[safe] = np.minimum(soft[safe], 1.0)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def to_scores(mask: np.ndarray, label_map, margin_sigma_px: float = 0, margin_sigma_m: float | None = None,
              gsd_m: float | None = None, margin_px: float = 0, margin_m: float | None = None,
              source: str | os.PathLike | None = None, return_valid: bool = False):
    """Class mask -> continuous safety scores on the 3-grade scale (0, 0.5, 1), with optional margins.

    Args:
        mask, label_map, source: as in `to_ranks`.
        margin_sigma_px: Ch. 3 Gaussian margin, standard deviation in pixels (0 = none); see `gaussian_margin`.
        margin_sigma_m, gsd_m: the same in metres with the ground sampling distance (metres/pixel).
        margin_px, margin_m: optional Ch. 4 band around very unsafe pixels (set to unsafe, 0) applied first.
        return_valid: also return the valid mask.

    Returns:
        float32 (H, W) in [0, 1]; ignored pixels are 0 (counted as unsafe, like `SafetyMap.from_ranks`).
        With return_valid=True: (scores, valid) where valid is bool (H, W), False on ignored pixels;
        use it to exclude those pixels from losses and metrics.
    """
    grades = to_ranks(mask, label_map, levels=3, margin_px=margin_px, margin_m=margin_m, gsd_m=gsd_m, source=source)
    valid = grades != IGNORE
    table = np.zeros(256, dtype=np.float32)
    table[:3] = GRADE_SCORES
    scores = table[grades]
    sigma = margin_px_from_m(margin_sigma_m, gsd_m, margin_sigma_px)
    if sigma < 0:
        raise SafelandError(f"margin_sigma_px must be >= 0 pixels, got {margin_sigma_px}")
    if sigma > 0:
        scores = gaussian_margin(scores, valid, sigma)
        scores[~valid] = 0.0
    return (scores, valid) if return_valid else scores
