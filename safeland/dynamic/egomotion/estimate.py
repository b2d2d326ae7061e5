"""Homography estimation between two frames: the patch-NCC pyramid, ORB/SIFT features, and the hybrid of both
(see the package docstring for the methods)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from safeland.dynamic.egomotion.geometry import _check_h, _check_mask, _scale_homography, _to_gray, _to_scaled, map_points
from safeland.errors import SafelandError

__all__ = ["METHODS", "DEFAULT_METHOD", "HomographyInfo", "EstimatorConfig", "PreparedFrame", "estimate_homography",
           "prepare_frame"]

METHODS = ("ncc", "orb", "sift", "hybrid")
DEFAULT_METHOD = "hybrid"


@dataclass
class HomographyInfo:
    """Quality report of one homography estimate.

    Attributes:
        method: the method that produced it.
        n_matches: correspondences that passed matching (NCC peak / ratio test) at the finest level.
        n_inliers: RANSAC inliers among them.
        inlier_ratio: n_inliers / n_matches (0 when there are no matches).
        residual_px: RMS reprojection error of the inliers, in input pixels of frame B (inf when none).
        coverage: area of the convex hull of the inliers in frame A / frame area, in [0, 1]: H is only
            constrained where the inliers are, and extrapolates to the rest of the frame.
        reliable: False when H should not be trusted (see `reason`).
        reason: why the estimate is unreliable ("" when reliable).
        time_s: wall time of the estimate in seconds.
        used_prior: whether the prior guided the search.
    """

    method: str
    n_matches: int = 0
    n_inliers: int = 0
    inlier_ratio: float = 0.0
    residual_px: float = float("inf")
    coverage: float = 0.0
    reliable: bool = False
    reason: str = ""
    time_s: float = 0.0
    used_prior: bool = False

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "method": self.method, "n_matches": int(self.n_matches), "n_inliers": int(self.n_inliers),
            "inlier_ratio": round(float(self.inlier_ratio), 4),
            "residual_px": None if not math.isfinite(self.residual_px) else round(float(self.residual_px), 4),
            "coverage": round(float(self.coverage), 4),
            "reliable": bool(self.reliable), "reason": self.reason, "time_s": round(float(self.time_s), 5),
            "used_prior": bool(self.used_prior),
        }


@dataclass
class EstimatorConfig:
    """Tuning of the estimators (defaults chosen by `benchmarks/bench_egomotion.py`).

    Attributes:
        work_width_px: frames wider than this are downscaled to it before matching (speed); H is scaled back.
        levels: pyramid levels of the NCC method (level 0 = working resolution, each next one half size).
        patch_px: NCC template side in pixels at every pyramid level (at the 640-px working width a 24-px
            template covers about 48x48 pixels of a 1280x720 frame, the thesis' 50x50).
        grid: (columns, rows) of cells; each cell contributes at most one patch, its most textured spot.
        search_px: NCC search radius around the predicted location, per level (thesis: +-10 px).
        max_motion_frac: without a prior, the coarsest level searches +- this fraction of its larger side.
        min_ncc: minimum correlation peak for a match.
        min_texture: minimum structure-tensor eigenvalue (gray levels^2 per pixel) for a patch to be used;
            texture-less patches give flat, ambiguous correlation surfaces.
        n_features: ORB/SIFT keypoints per frame.
        ratio: Lowe ratio test for ORB/SIFT matches.
        ransac_px: RANSAC inlier threshold in working-resolution pixels.
        min_inliers, min_inlier_ratio, max_residual_px: reliability thresholds (residual in input pixels).
        max_scale_change: estimates that scale the frame by more than this factor (or less than its inverse)
            are flagged unreliable: between consecutive video frames that means a wrong fit.
        seed: random seed (RANSAC is seeded through cv2.setRNGSeed for repeatable results).
    """

    work_width_px: int = 640
    levels: int = 3
    patch_px: int = 24
    grid: tuple[int, int] = (12, 7)
    search_px: int = 10
    max_motion_frac: float = 0.2
    min_ncc: float = 0.6
    min_texture: float = 4.0
    n_features: int = 1500
    ratio: float = 0.8
    ransac_px: float = 1.5
    min_inliers: int = 12
    min_inlier_ratio: float = 0.3
    max_residual_px: float = 3.0
    max_scale_change: float = 2.0
    seed: int = 0


def _resize_one(g, m, cfg):
    """A gray frame and its mask at the working resolution, and the factors (sx, sy) actually applied."""
    h, w = g.shape
    s = min(1.0, cfg.work_width_px / float(w))
    sx = sy = 1.0
    if s < 1.0:
        size = (max(1, round(w * s)), max(1, round(h * s)))
        sx, sy = size[0] / float(w), size[1] / float(h)  # the factors actually applied (rounded sizes)
        g = cv2.resize(g, size, interpolation=cv2.INTER_AREA)
        # A mask pixel that is partly masked stays masked (area > 0): movers must not leak in.
        m = None if m is None else cv2.resize(m.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0
    return g, m, sx, sy


def _resize_inputs(ga, gb, ma, mb, cfg):
    ga, ma, sx, sy = _resize_one(ga, ma, cfg)
    gb, mb, _, _ = _resize_one(gb, mb, cfg)
    return ga, gb, ma, mb, sx, sy


def _pyramid(g, m, levels: int):
    """The NCC pyramid of a working-resolution frame (level 0 = itself, each next pyrDown) and its mask's."""
    imgs, masks = [g], [m]
    for _ in range(1, levels):
        imgs.append(cv2.pyrDown(imgs[-1]))
        prev = masks[-1]
        # float so that a partly masked pixel stays masked (uint8 averaging would round it away)
        masks.append(None if prev is None else cv2.resize(prev.astype(np.float32),
                                                          (imgs[-1].shape[1], imgs[-1].shape[0]),
                                                          interpolation=cv2.INTER_AREA) > 0)
    return imgs, masks


def _level_centres(pyr, masks, cfg) -> list[np.ndarray]:
    """Frame A's patch centres per pyramid level (textured, away from its movers)."""
    out = []
    for lev, (A, q) in enumerate(zip(pyr, masks)):
        # Coarser levels only need to bring the next level within its +-search_px: half the patches.
        grid = cfg.grid if lev == 0 else (max(3, cfg.grid[0] // 2), max(2, cfg.grid[1] // 2))
        # Coarse patches span a large area: tolerate a little of a mover in them (20 %) rather than lose
        # the level to a large mask; the finest level, which fixes the accuracy, uses none.
        out.append(_select_patches(A, q, cfg.patch_px, grid, cfg.min_texture, margin=0,
                                   max_masked_frac=0.0 if lev == 0 else 0.2))
    return out


@dataclass
class PreparedFrame:
    """Frame A's share of an NCC estimate, which needs nothing of frame B: its working-resolution pyramid, its
    mask's, and its patch centres per level (`prepare_frame`). Made ahead of time, e.g. in a worker thread while
    B's detections are computed, it gives the same estimate as without it."""

    gray: np.ndarray           # the (H, W) uint8 frame it was made from (`estimate_homography` checks identity)
    mask: np.ndarray | None    # and its mask
    config: EstimatorConfig
    pyramid: list
    masks: list
    centres: list
    sx: float
    sy: float


def prepare_frame(gray: np.ndarray, mask: np.ndarray | None = None,
                  config: EstimatorConfig | None = None) -> PreparedFrame:
    """`PreparedFrame` of a gray frame (H, W) uint8 and its bool mask (True = exclude) as frame A."""
    cfg = config or EstimatorConfig()
    g = _to_gray(gray, "frame_a")
    m = _check_mask(mask, g.shape, "mask")
    s, sm, sx, sy = _resize_one(g, m, cfg)
    pyr, masks = _pyramid(s, sm, cfg.levels)
    return PreparedFrame(gray=gray, mask=mask, config=cfg, pyramid=pyr, masks=masks,
                         centres=_level_centres(pyr, masks, cfg), sx=sx, sy=sy)


def _sane(H: np.ndarray, shape: tuple[int, int], max_scale: float) -> str:
    """'' if H is a plausible inter-frame motion of a frame of `shape`, else the reason."""
    if H is None or not np.isfinite(H).all():
        return "degenerate homography"
    h, w = shape
    c = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float64)
    hom = c @ H[:, :2].T + H[:, 2]
    if (hom[:, 2] <= 1e-9).any():
        return "homography maps frame corners beyond the horizon"
    m = hom[:, :2] / hom[:, 2:3]
    area0 = float((w - 1) * (h - 1))
    x, y = m[:, 0], m[:, 1]
    area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    if area <= 0:
        return "homography flips the frame"
    ratio = area / area0
    if not (1.0 / max_scale ** 2 <= ratio <= max_scale ** 2):
        return f"homography scales the frame area by {ratio:.2f}, beyond the plausible inter-frame motion"
    # Convexity: a valid planar motion keeps the corner quadrilateral convex.
    d = np.roll(m, -1, axis=0) - m
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    if not ((cross > 0).all() or (cross < 0).all()):
        return "homography folds the frame (non-convex corner quadrilateral)"
    return ""


def _texture_map(g: np.ndarray, patch: int) -> np.ndarray:
    """Smallest structure-tensor eigenvalue over a patch-sized window: float32 (H, W).

    High where a patch pins down both x and y shifts (corners, texture); low on flat areas and straight
    edges, whose correlation peaks are ambiguous. For uint8 input cv2.cornerMinEigenVal returns the
    block mean of squared Sobel gradients divided by 16 * 255^2; times 255^2 / 4 that is the eigenvalue of
    the mean squared (central-difference) gradient, in gray levels^2 per pixel.
    """
    block = max(3, patch // 2) | 1
    return cv2.cornerMinEigenVal(g, block, ksize=3) * (255.0 * 255.0 / 4.0)


def _select_patches(g: np.ndarray, mask: np.ndarray | None, patch: int, grid: tuple[int, int],
                    min_texture: float, margin: int, max_masked_frac: float = 0.0) -> np.ndarray:
    """Patch centres (N, 2) int (x, y): per grid cell the most textured spot whose patch avoids the mask.

    A patch may contain at most `max_masked_frac` of masked pixels (0 = none).
    """
    h, w = g.shape
    half = patch // 2
    lo = half + margin
    if w - 2 * lo < 1 or h - 2 * lo < 1:
        return np.zeros((0, 2), dtype=np.int64)
    tex = _texture_map(g, patch)
    if mask is not None and mask.any():
        # Any masked pixel inside the patch footprint disqualifies that centre.
        frac = cv2.boxFilter(mask.astype(np.float32), -1, (patch + 2, patch + 2), normalize=True)
        near = frac > max_masked_frac
        tex = np.where(near, -1.0, tex)
    gx, gy = grid
    xs = np.linspace(lo, w - lo, gx + 1).astype(int)
    ys = np.linspace(lo, h - lo, gy + 1).astype(int)
    out = []
    for j in range(gy):
        for i in range(gx):
            cell = tex[ys[j]:max(ys[j + 1], ys[j] + 1), xs[i]:max(xs[i + 1], xs[i] + 1)]
            if cell.size == 0:
                continue
            k = int(np.argmax(cell))
            r, c = divmod(k, cell.shape[1])
            if cell[r, c] >= min_texture:
                out.append((xs[i] + c, ys[j] + r))
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def _subpixel_offsets(nbh: np.ndarray) -> np.ndarray:
    """Parabola-fit offsets (dx, dy), each in [-0.5, 0.5], of correlation peaks (all away from the result's
    edges), in float32 as the results are: nbh float32 (N, 5) = (left, peak, right, up, down) -> float64 (N, 2).
    One vectorised call per pyramid level instead of one per patch."""
    def off(m1, z, p1):
        den = m1 - 2 * z + p1
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(den >= 0, 0.0, np.clip(0.5 * (m1 - p1) / den, -0.5, 0.5)).astype(np.float64)

    left, peak, right, up, down = nbh.T
    return np.stack([off(left, peak, right), off(up, peak, down)], axis=1)


def _ncc_level(ga: np.ndarray, gb_w: np.ndarray, centres: np.ndarray, patch: int, radius: int,
               min_ncc: float) -> tuple[np.ndarray, np.ndarray]:
    """Match patches of A around `centres` in B (already warped into A's frame) within +-radius.

    Returns (src (N,2) float64 centres in A, offset (N,2) float64 found in the warped B).
    """
    h, w = ga.shape
    half = patch // 2
    src, off, nbh = [], [], []
    for x, y in centres:
        tpl = ga[y - half:y - half + patch, x - half:x - half + patch]
        x0, y0 = x - half - radius, y - half - radius
        x1, y1 = x0 + patch + 2 * radius, y0 + patch + 2 * radius
        # Clip the search window to the frame; the template itself is always inside A.
        cx0, cy0, cx1, cy1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        if cx1 - cx0 < patch + 2 or cy1 - cy0 < patch + 2:
            continue
        win = gb_w[cy0:cy1, cx0:cx1]
        res = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
        _, peak, _, (pc, pr) = cv2.minMaxLoc(res)
        if not (peak >= min_ncc) or pc in (0, res.shape[1] - 1) or pr in (0, res.shape[0] - 1):
            continue  # weak, or on the window edge (the true peak may lie outside the search range)
        # the peak is inside the result (checked above): its row and column neighbours, for the sub-pixel fit
        nbh.append((res[pr, pc - 1], res[pr, pc], res[pr, pc + 1], res[pr - 1, pc], res[pr + 1, pc]))
        src.append((x, y))
        off.append((cx0 + pc + half - x, cy0 + pr + half - y))
    off = np.asarray(off, dtype=np.float64).reshape(-1, 2)
    if len(off):
        off += _subpixel_offsets(np.asarray(nbh, dtype=np.float32))
    return np.asarray(src, dtype=np.float64).reshape(-1, 2), off


def _fit(src: np.ndarray, dst: np.ndarray, thr: float, similarity: bool = False):
    """Robust fit -> (H or None, inlier bool (N,))."""
    n = len(src)
    if n < (3 if similarity else 4):
        return None, np.zeros(n, dtype=bool)
    if similarity:
        A, inl = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=thr,
                                             maxIters=2000, confidence=0.995)
        if A is None:
            return None, np.zeros(n, dtype=bool)
        return np.vstack([A, [0, 0, 1]]), inl.ravel().astype(bool)
    H, inl = cv2.findHomography(src, dst, cv2.RANSAC, thr, maxIters=2000, confidence=0.995)
    if H is None:
        return None, np.zeros(n, dtype=bool)
    return H / H[2, 2], inl.ravel().astype(bool)


def _ncc_estimate(ga, gb, ma, mb, prior_s, cfg, prepared: PreparedFrame | None = None):
    """Patch-NCC pyramid on working-resolution images (frame A's share from `prepared` when given). Returns
    (H_s, src, dst, n_matches, reason)."""
    if prepared is None:
        pa, qa = _pyramid(ga, ma, cfg.levels)
        centres_a = _level_centres(pa, qa, cfg)
    else:
        pa, qa, centres_a = prepared.pyramid, prepared.masks, prepared.centres
    pb, qb = _pyramid(gb, mb, cfg.levels)
    # Coarsest level first. Without a prior the coarsest search must span the largest expected motion.
    H = np.eye(3) if prior_s is None else prior_s.copy()
    src = dst = np.zeros((0, 2))
    n_matches = 0
    reason = ""
    estimated = False  # whether any level has produced an estimate yet
    for lev in range(cfg.levels - 1, -1, -1):
        f = 2.0 ** lev
        # pyrDown keeps the even pixels: x_level = x / f.
        Hl = _to_scaled(H, 1.0 / f, centre=False)
        A, B = pa[lev], pb[lev]
        if prior_s is None and not estimated:
            radius = max(cfg.search_px, int(math.ceil(cfg.max_motion_frac * max(A.shape))))
        else:
            radius = cfg.search_px
        # Warp B into A's frame with the current estimate, so only a small residual shift is left and
        # rotation/scale no longer decorrelate the patches: B_w(x) = B(H x).
        Bw = cv2.warpPerspective(B, Hl, (A.shape[1], A.shape[0]), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                 borderMode=cv2.BORDER_REFLECT)
        centres = centres_a[lev]
        if len(centres) < 4:
            if lev > 0:
                continue  # try the finer level, which has more room between masked areas
            return None, src, dst, 0, "too few textured patches outside the mask (texture-less or blank frame)"
        s_l, o_l = _ncc_level(A, Bw, centres, cfg.patch_px, radius, cfg.min_ncc)
        d_l = map_points(Hl, s_l + o_l) if len(s_l) else s_l
        if qb[lev] is not None and len(d_l) and qb[lev].any():
            # Drop matches whose patch in B overlaps B's movers (same tolerance as for A).
            near_b = cv2.boxFilter(qb[lev].astype(np.float32), -1, (cfg.patch_px + 2,) * 2) > \
                (0.0 if lev == 0 else 0.2)
            xi = np.clip(np.rint(d_l[:, 0]).astype(int), 0, B.shape[1] - 1)
            yi = np.clip(np.rint(d_l[:, 1]).astype(int), 0, B.shape[0] - 1)
            keep = ~near_b[yi, xi]
            s_l, d_l = s_l[keep], d_l[keep]
        coarse = prior_s is None and not estimated
        Hn, inl = _fit(s_l, d_l, cfg.ransac_px * (1.0 if lev == 0 else 1.5), similarity=coarse)
        if Hn is None or inl.sum() < (3 if coarse else 6):
            if lev == 0:
                return None, s_l * f, d_l * f, len(s_l), "too few patch matches"
            continue  # keep the current estimate and try the finer level with it
        why = _sane(Hn, A.shape, cfg.max_scale_change)
        if why:
            if lev == 0:
                return None, s_l, d_l, len(s_l), why
            continue
        H = _scale_homography(Hn, 1.0 / f, centre=False)
        src, dst = s_l * f, d_l * f
        n_matches = len(s_l)
        estimated = True
    return H, src, dst, n_matches, reason


_FEATURE_CACHE: dict = {}


def _feature_estimate(ga, gb, ma, mb, method, cfg):
    key = (method, cfg.n_features)
    det = _FEATURE_CACHE.get(key)
    if det is None:
        det = cv2.ORB_create(nfeatures=cfg.n_features, fastThreshold=10) if method == "orb" else \
            cv2.SIFT_create(nfeatures=cfg.n_features)
        _FEATURE_CACHE[key] = det
    dm_a = None if ma is None else (~ma).astype(np.uint8) * 255
    dm_b = None if mb is None else (~mb).astype(np.uint8) * 255
    ka, da = det.detectAndCompute(ga, dm_a)
    kb, db = det.detectAndCompute(gb, dm_b)
    empty = np.zeros((0, 2))
    if da is None or db is None or len(ka) < 8 or len(kb) < 8:
        return None, empty, empty, 0, "too few keypoints outside the mask (texture-less or blank frame)"
    norm = cv2.NORM_HAMMING if method == "orb" else cv2.NORM_L2
    knn = cv2.BFMatcher(norm).knnMatch(da, db, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < cfg.ratio * m[1].distance]
    src = np.float64([ka[m.queryIdx].pt for m in good]).reshape(-1, 2)
    dst = np.float64([kb[m.trainIdx].pt for m in good]).reshape(-1, 2)
    H, inl = _fit(src, dst, cfg.ransac_px)
    if H is None:
        return None, src, dst, len(src), "too few keypoint matches"
    return H, src, dst, len(src), ""


def estimate_homography(frame_a: np.ndarray, frame_b: np.ndarray, mask: np.ndarray | None = None,
                        method: str = DEFAULT_METHOD, prior: np.ndarray | None = None,
                        mask_b: np.ndarray | None = None,
                        config: EstimatorConfig | None = None,
                        prepared_a: PreparedFrame | None = None) -> tuple[np.ndarray, HomographyInfo]:
    if method != "hybrid":
        return _estimate(frame_a, frame_b, mask, method, prior, mask_b, config, prepared_a)
    t0 = time.perf_counter()
    H, info = _estimate(frame_a, frame_b, mask, "ncc", prior, mask_b, config, prepared_a)
    if not info.reliable:
        Ho, info_o = _estimate(frame_a, frame_b, mask, "orb", None, mask_b, config)
        if info_o.reliable:
            Hn, info_n = _estimate(frame_a, frame_b, mask, "ncc", Ho, mask_b, config, prepared_a)
            H, info = (Hn, info_n) if info_n.reliable else (Ho, info_o)
        elif info_o.n_inliers > info.n_inliers:
            H, info = Ho, info_o
    info.method = "hybrid"
    info.time_s = time.perf_counter() - t0
    return H, info


# The public docstring lives on _estimate (shared by all methods) and is copied onto estimate_homography.
def _estimate(frame_a: np.ndarray, frame_b: np.ndarray, mask: np.ndarray | None = None,
              method: str = DEFAULT_METHOD, prior: np.ndarray | None = None,
              mask_b: np.ndarray | None = None,
              config: EstimatorConfig | None = None,
              prepared_a: PreparedFrame | None = None) -> tuple[np.ndarray, HomographyInfo]:
    """Homography mapping pixels of frame_a into frame_b, from the static background.

    Args:
        frame_a, frame_b: uint8 RGB (H, W, 3) or gray (H, W) frames of the same size.
        mask: (H, W) bool for frame_a, True = exclude (moving objects; see `boxes_to_mask`).
        method: "ncc" (patch-NCC pyramid), "orb", "sift" or "hybrid" (NCC, ORB-initialised where NCC
            fails); default `DEFAULT_METHOD`.
        prior: (3, 3) guess of the same mapping (e.g. the previous frame pair's H): the NCC search is
            centred on it (+-`search_px` per level) instead of spanning the largest expected motion.
            Ignored by the feature methods, whose matching is global.
        mask_b: optional (H, W) bool exclusion mask for frame_b (its movers).
        config: tuning; `EstimatorConfig()` by default.
        prepared_a: `prepare_frame(frame_a, mask, config)` made beforehand (the NCC method then skips frame A's
            share); ignored unless made from these very frame_a, mask and config objects.

    Returns:
        (H, info): H (3, 3) float64 with H[2, 2] = 1, mapping (x, y, 1) of frame_a to frame_b in input
        pixels; the identity (or the prior) when nothing could be estimated. `info.reliable` says whether
        to trust it.
    """
    t0 = time.perf_counter()
    cfg = config or EstimatorConfig()
    if method not in METHODS:
        raise SafelandError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    ga = _to_gray(frame_a, "frame_a")
    gb = _to_gray(frame_b, "frame_b")
    if ga.shape != gb.shape:
        raise SafelandError(f"frame sizes differ: frame_a is {ga.shape[1]}x{ga.shape[0]}, frame_b is "
                            f"{gb.shape[1]}x{gb.shape[0]}; resize both frames to the same size")
    if min(ga.shape) < 32:
        raise SafelandError(f"frames of {ga.shape[1]}x{ga.shape[0]} px are too small for motion estimation "
                            "(need at least 32x32)")
    ma = _check_mask(mask, ga.shape, "mask")
    mb = _check_mask(mask_b, ga.shape, "mask_b")
    pr = None if prior is None else _check_h(prior, "prior")
    info = HomographyInfo(method=method, used_prior=pr is not None and method in ("ncc", "hybrid"))
    cv2.setRNGSeed(cfg.seed)
    prep = prepared_a if (prepared_a is not None and method == "ncc" and prepared_a.gray is frame_a
                          and prepared_a.mask is mask and prepared_a.config is cfg) else None
    if prep is None:
        sa, sb, sma, smb, sx, sy = _resize_inputs(ga, gb, ma, mb, cfg)
    else:
        sa, sma, sx, sy = prep.pyramid[0], prep.masks[0], prep.sx, prep.sy
        sb, smb, _, _ = _resize_one(gb, mb, cfg)
    if method == "ncc":
        prior_s = None if pr is None else _to_scaled(pr, sx, sy)
        Hs, src, dst, n, reason = _ncc_estimate(sa, sb, sma, smb, prior_s, cfg, prep)
    else:
        Hs, src, dst, n, reason = _feature_estimate(sa, sb, sma, smb, method, cfg)
    info.n_matches = int(n)
    fallback = np.eye(3) if pr is None else pr
    if Hs is None:
        info.reason = reason
        info.time_s = time.perf_counter() - t0
        return fallback.copy(), info
    H = _scale_homography(Hs, sx, sy)
    # Residuals in input pixels, over the correspondences used by the final fit.
    scale = np.array([sx, sy])
    src_in = (src + 0.5) / scale - 0.5
    dst_in = (dst + 0.5) / scale - 0.5
    err = np.linalg.norm(map_points(H, src_in) - dst_in, axis=1) if len(src_in) else np.zeros(0)
    inl = err <= cfg.ransac_px / min(sx, sy)
    info.n_inliers = int(inl.sum())
    info.inlier_ratio = info.n_inliers / max(1, info.n_matches)
    info.residual_px = float(np.sqrt(np.mean(err[inl] ** 2))) if inl.any() else float("inf")
    if inl.sum() >= 3:
        hull = cv2.convexHull(src_in[inl].astype(np.float32))
        info.coverage = float(min(1.0, cv2.contourArea(hull) / float(ga.shape[0] * ga.shape[1])))
    why = _sane(H, ga.shape, cfg.max_scale_change)
    if not why and info.n_inliers < cfg.min_inliers:
        why = f"only {info.n_inliers} inliers (need {cfg.min_inliers})"
    if not why and info.inlier_ratio < cfg.min_inlier_ratio:
        why = f"inlier ratio {info.inlier_ratio:.2f} below {cfg.min_inlier_ratio}"
    if not why and info.residual_px > cfg.max_residual_px:
        why = f"residual {info.residual_px:.2f} px above {cfg.max_residual_px} px"
    info.reliable = not why
    info.reason = why
    info.time_s = time.perf_counter() - t0
    if why.startswith("homography"):
        return fallback.copy(), info
    return H, info


estimate_homography.__doc__ = _estimate.__doc__
