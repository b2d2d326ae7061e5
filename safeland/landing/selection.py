"""Landing-site selection: a SafetyMap + LandingSpec -> ranked, distinct LandingSites, or a refusal with numbers.

`select_sites` applies the spec's rule to the map, then runs one of two paths: `_select_in_image` (nadir
camera, plain m/px scale or pixels only) or `_select_on_ground` (pitched camera, rectified ground raster).
Both share `_pick` (scoring + NMS) and `_finish` (statistics in the image, reasons, refusal).

How it works (see docs/landing.md):
1. Landable mask: pixels whose rank is at least the mode's minimum (nominal: safe, emergency: moderately
   safe, threshold: the user's `min_rank`) and whose confidence is at least `min_confidence`. Unknown (255)
   ranks, low-confidence pixels and everything outside the image count as unsafe.
2. Working raster: for a nadir camera (or a plain m/px scale, or pixels only) the map itself, whose ground
   sampling distance is constant. For a pitched camera the map is rectified onto a north-up ground raster
   (homography through the ground plane) at about the centre GSD, so the footprint is a plain disc there.
3. Clearance = Euclidean distance transform of the landable mask minus half a pixel (distance from a pixel
   centre to the edge of the nearest unsafe pixel). A centre is feasible when clearance >= footprint radius.
4. Preference score in [0, 1] for each feasible centre = weighted sum of
   clearance: (clearance - radius) / radius, clipped to [0, 1] (spare room around the footprint);
   safety: mean safety score inside the footprint;
   nadir: 1 - distance to the nadir point / largest such distance in the raster (prefer short flights).
   Default weights 0.4 / 0.4 / 0.2. In emergency mode, sites whose footprint holds any moderately safe pixel
   are ranked after every site that is fully safe.
5. Greedy non-maximum suppression: the best centre wins, centres closer than two radii (overlapping discs)
   are removed, repeat up to `top_k`.
6. Each site is checked again in the original image (its disc, or for a pitched camera its exact projected
   ellipse, must hold landable pixels only), and its statistics are computed there.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Callable

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.landing import geometry as geo
from safeland.landing.spec import DEFAULT_WEIGHTS, MODES, LandingSpec, is_pitched
from safeland.types import IGNORE, RANK_NAMES, Camera, LandingSite, SafetyMap

__all__ = ["DEFAULT_WEIGHTS", "MODES", "SiteSelection", "select_sites", "ranks_on_five_levels", "clearance_px",
           "disc_offsets", "disc_mask"]

SAFE_RANK = 3  # emergency mode ranks sites that hold anything below this after fully safe ones
_MAX_RECHECK_FAILURES = 50


@dataclass
class SiteSelection:
    """The answer of `select_sites`: ranked sites, or none and the reason in numbers.

    Attributes:
        sites: best first; empty when refused.
        refusal: why no site was given (None when there are sites).
        mode, min_rank, min_confidence: the rule that made the landable mask (ranks on the 0..4 scale).
        required_radius_px: footprint radius in working-raster pixels (the map's pixels unless `rectified`).
        required_radius_m: footprint radius on the ground (aircraft half-size + margin), None without a scale.
        largest_safe_radius_px / _m: radius of the largest disc of landable ground in the working raster.
        landable_fraction: share of map pixels that are landable under the rule, in [0, 1].
        gsd_m: metres per working-raster pixel (None without a scale).
        rectified: True when selection ran on a ground-plane raster (pitched camera).
        weights: the normalised preference weights used.
    """

    sites: list[LandingSite]
    refusal: str | None
    mode: str
    min_rank: int
    min_confidence: float
    required_radius_px: float
    required_radius_m: float | None
    largest_safe_radius_px: float
    largest_safe_radius_m: float | None
    landable_fraction: float
    gsd_m: float | None
    rectified: bool
    weights: dict[str, float] = field(default_factory=dict)

    @property
    def best(self) -> LandingSite | None:
        return self.sites[0] if self.sites else None

    def to_dict(self) -> dict:
        """JSON-ready dict (the `result` part of the sites schema)."""
        def r(v):
            return None if v is None else round(float(v), 4)
        return {
            "refusal": self.refusal,
            "mode": self.mode,
            "min_rank": int(self.min_rank),
            "min_confidence": r(self.min_confidence),
            "required_radius_px": r(self.required_radius_px),
            "required_radius_m": r(self.required_radius_m),
            "largest_safe_radius_px": r(self.largest_safe_radius_px),
            "largest_safe_radius_m": r(self.largest_safe_radius_m),
            "landable_fraction": r(self.landable_fraction),
            "gsd_m": r(self.gsd_m),
            "rectified": bool(self.rectified),
            "weights": {k: r(v) for k, v in self.weights.items()},
            "sites": [s.to_dict() for s in self.sites],
        }


# ----------------------------------------------------------------------------------------------- helpers

def ranks_on_five_levels(safety_map: SafetyMap) -> np.ndarray:
    """The map's ranks on the 0..4 scale, uint8 (H, W), 255 = unknown.

    5-level maps keep their ranks; other level counts are spread onto 0..4 (3 levels: 0, 2, 4); score-only
    maps are binned: rank = round(4 * score).
    """
    if safety_map.ranks is None:
        return np.clip(np.rint(safety_map.score * 4.0), 0, 4).astype(np.uint8)
    ranks = np.asarray(safety_map.ranks)
    known = ranks != IGNORE
    levels = int(safety_map.levels)
    if levels < 2:
        raise SafelandError(f"the safety map must have at least 2 levels, got {levels}")
    if known.any() and int(ranks[known].max()) >= levels:
        raise SafelandError(f"the safety map has ranks up to {int(ranks[known].max())} but only {levels} levels")
    if levels == 5:
        return ranks.astype(np.uint8)
    out = np.full(ranks.shape, IGNORE, dtype=np.uint8)
    out[known] = np.rint(ranks[known].astype(np.float64) * 4.0 / (levels - 1)).astype(np.uint8)
    return out


def clearance_px(mask: np.ndarray) -> np.ndarray:
    """Distance (px) from each landable pixel centre to the edge of the nearest non-landable pixel.

    Args:
        mask: bool (H, W), True = landable. Everything outside the array counts as non-landable.

    Returns:
        float32 (H, W): Euclidean distance transform - 0.5 on landable pixels, -1 elsewhere.
    """
    padded = np.pad(mask.astype(np.uint8), 1)  # outside the picture is unseen ground: unsafe
    dt = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    return np.where(mask, dt - 0.5, -1.0).astype(np.float32, copy=False)  # float32 already: no copy


def disc_offsets(radius_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Integer (dy, dx) offsets of the pixel centres within `radius_px` of the origin."""
    r_int = int(math.floor(radius_px))
    dy, dx = np.mgrid[-r_int:r_int + 1, -r_int:r_int + 1]
    keep = dx * dx + dy * dy <= radius_px * radius_px + 1e-9
    return dy[keep], dx[keep]


def disc_mask(shape: tuple[int, int], center_px: tuple[float, float], radius_px: float) -> np.ndarray:
    """bool (H, W): pixel centres within `radius_px` of `center_px` (x, y)."""
    h, w = shape
    out = np.zeros((h, w), bool)
    cx, cy = float(center_px[0]), float(center_px[1])
    if not (math.isfinite(cx) and math.isfinite(cy) and math.isfinite(radius_px)):
        return out
    reach = max(float(radius_px), 0.0) + 1.0  # the test below decides; this only bounds the box
    y0, y1 = max(0, int(math.floor(cy - reach))), min(h, int(math.ceil(cy + reach)) + 1)
    x0, x1 = max(0, int(math.floor(cx - reach))), min(w, int(math.ceil(cx + reach)) + 1)
    if y0 < y1 and x0 < x1:
        ys, xs = np.ogrid[y0:y1, x0:x1]
        out[y0:y1, x0:x1] = (xs - cx) ** 2 + (ys - cy) ** 2 <= radius_px * radius_px + 1e-9
    return out


def _mean_in_disc(values: np.ndarray, radius_px: float) -> np.ndarray:
    dy, dx = disc_offsets(radius_px)
    r_int = int(math.floor(radius_px))
    kernel = np.zeros((2 * r_int + 1, 2 * r_int + 1), np.float32)
    kernel[dy + r_int, dx + r_int] = 1.0
    kernel /= kernel.sum()
    return cv2.filter2D(values.astype(np.float32), -1, kernel, borderType=cv2.BORDER_CONSTANT)


@dataclass
class _Raster:
    """Arrays selection runs on (the map itself, or its rectification onto the ground)."""

    landable: np.ndarray      # bool (h, w)
    core: np.ndarray | None   # bool (h, w): rank >= safe and confident (emergency tiering), None otherwise
    score: np.ndarray         # float32 (h, w) in [0, 1]
    nadir_xy: tuple[float, float]
    gsd_m: float | None       # metres per raster pixel


@dataclass
class _Candidate:
    """A centre chosen on the working raster, with the terms of its preference score."""

    x: int
    y: int
    clearance: float   # raster pixels
    total: float
    tier: int          # 1 = holds moderately safe ground (emergency), ranked after tier 0
    clear_term: float
    safety_term: float
    nadir_term: float
    dist: float        # raster pixels from the nadir point


@dataclass
class _Placed:
    """A candidate placed in the original image: the footprint region its statistics are computed on."""

    center_px: tuple[float, float]
    region: np.ndarray                   # bool (H, W)
    radius_px: float                     # image pixels (equal-area radius for an ellipse)
    ellipse_center_px: tuple[float, float]
    ellipse_px: tuple[float, float, float]
    center_m: tuple[float, float] | None
    clearance_m: float | None
    clearance_px: float


@dataclass
class _Landable:
    """The spec's rule applied to the map, in the image."""

    score: np.ndarray               # float32 (H, W)
    conf: np.ndarray | None         # float32 (H, W)
    ranks5: np.ndarray              # uint8 (H, W), 0..4, 255 unknown
    landable: np.ndarray            # bool (H, W)
    core: np.ndarray | None         # bool (H, W) in emergency mode
    rule: str                       # e.g. "rank >= safe and confidence >= 0.5"


@functools.lru_cache(maxsize=4)
def _nadir_terms(h: int, w: int, nx: float, ny: float) -> tuple[np.ndarray, np.ndarray]:
    """(distance of each pixel from the nadir point, the nadir preference term 1 - distance / farthest corner),
    float64 (h, w), read-only: the same for every frame of a video, so kept (a few ms per 640x360 map)."""
    ys, xs = np.mgrid[:h, :w]
    dist = np.hypot(xs - nx, ys - ny)
    corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], dtype=np.float64)
    d_ref = max(float(np.hypot(corners[:, 0] - nx, corners[:, 1] - ny).max()), 1e-9)
    nadir_term = 1.0 - np.clip(dist / d_ref, 0.0, 1.0)
    dist.setflags(write=False)
    nadir_term.setflags(write=False)
    return dist, nadir_term


def _pick(raster: _Raster, clear: np.ndarray, radius_px: float, weights: dict[str, float], top_k: int,
          accept: Callable[[int, int], bool]) -> list[_Candidate]:
    """Feasible centres scored and thinned by NMS; `accept(x, y)` re-checks each one in the image.

    `clear` is `clearance_px(raster.landable)`, float32 (h, w).
    """
    feasible = clear >= radius_px
    if not feasible.any():
        return []
    h, w = clear.shape
    clear_term = np.clip((clear - radius_px) / radius_px, 0.0, 1.0)
    safety_term = _mean_in_disc(raster.score, radius_px)
    dist, nadir_term = _nadir_terms(h, w, float(raster.nadir_xy[0]), float(raster.nadir_xy[1]))
    total = (weights["clearance"] * clear_term + weights["safety"] * safety_term
             + weights["nadir"] * nadir_term).astype(np.float64, copy=False)  # float64 already: no copy
    if raster.core is not None:
        tier = (clearance_px(raster.core) < radius_px).astype(np.int8)
        key = np.where(feasible, total - 2.0 * tier, -np.inf)
    else:  # no tiering: the key is the total (total - 0.0 is total, bit for bit)
        tier = None
        key = np.where(feasible, total, -np.inf)

    picked: list[_Candidate] = []
    failures = 0
    sup = 2.0 * radius_px  # centres closer than this give overlapping discs
    s_int = int(math.ceil(sup))
    while len(picked) < top_k:
        idx = int(np.argmax(key))
        if not np.isfinite(key.flat[idx]):
            break
        y, x = divmod(idx, w)
        ok = accept(x, y)
        y0, y1, x0, x1 = max(0, y - s_int), min(h, y + s_int + 1), max(0, x - s_int), min(w, x + s_int + 1)
        wy, wx = np.ogrid[y0:y1, x0:x1]
        d2 = (wx - x) ** 2 + (wy - y) ** 2
        if ok:
            key[y0:y1, x0:x1][d2 < sup * sup] = -np.inf
            picked.append(_Candidate(x=x, y=y, clearance=float(clear[y, x]), total=float(total[y, x]),
                                     tier=int(tier[y, x]) if tier is not None else 0, clear_term=float(clear_term[y, x]),
                                     safety_term=float(safety_term[y, x]), nadir_term=float(nadir_term[y, x]),
                                     dist=float(dist[y, x])))
        else:
            failures += 1
            key[y0:y1, x0:x1][d2 <= radius_px * radius_px] = -np.inf
            if failures > _MAX_RECHECK_FAILURES:
                break
    return picked


# ----------------------------------------------------------------------------------------------- main API

def select_sites(safety_map: SafetyMap, spec: LandingSpec) -> SiteSelection:
    """Choose up to `spec.top_k` distinct landing sites on a safety map, or refuse with the reason in numbers.

    Args:
        safety_map: the map; `score` float32 (H, W) in [0, 1], `ranks` uint8 (H, W) (255 = unknown) or None,
            `confidence` float32 (H, W) in [0, 1] or None.
        spec: footprint, margin, ground scale or camera, rule and number of sites (see `LandingSpec`).

    Returns:
        A SiteSelection: sites best first, or no site and `refusal` saying why (never a site on unsafe ground).

    Raises:
        SafelandError: a map with NaN / infinite values or of the wrong type (the spec checked itself).
    """
    if not isinstance(spec, LandingSpec):
        raise SafelandError(f"select_sites needs a LandingSpec as spec, got {type(spec).__name__}")
    lm = _apply_rule(safety_map, spec)
    cam = geo.camera_for_shape(spec.camera, lm.score.shape) if spec.camera is not None else None
    if is_pitched(cam):
        if cam.altitude_m is None:  # a rescaled camera can turn anisotropic
            raise SafelandError("a pitched camera needs altitude_m to place the footprint on the ground")
        return _select_on_ground(lm, spec, cam)
    return _select_in_image(lm, spec, cam)


def landable_mask(safety_map: SafetyMap, spec: LandingSpec) -> np.ndarray:
    """bool (H, W): the pixels `select_sites` may land on under `spec` (rank floor, confidence, known rank).

    A site's footprint covers such pixels only, so a map that is lowered elsewhere gives the same sites
    (`Predictor.predict_with_cautious(needed=...)` skips the finer passes there).
    """
    return _apply_rule(safety_map, spec).landable


def _apply_rule(safety_map: SafetyMap, spec: LandingSpec) -> _Landable:
    """Check the map and mark its landable pixels under the spec's mode, rank floor and confidence."""
    if not isinstance(safety_map, SafetyMap):
        raise SafelandError(f"select_sites needs a SafetyMap, got {type(safety_map).__name__}")
    score = np.asarray(safety_map.score, dtype=np.float32)
    if score.ndim != 2 or score.size == 0:
        raise SafelandError(f"the safety map score must be a non-empty (H, W) array, got shape {score.shape}")
    if not np.isfinite(score).all():
        raise SafelandError("the safety map score contains NaN or infinite values; check the model output")
    conf = None
    if safety_map.confidence is not None:
        conf = np.asarray(safety_map.confidence, dtype=np.float32)
        if conf.shape != score.shape:
            raise SafelandError(f"safety map confidence shape {conf.shape} differs from score shape {score.shape}")
        if not np.isfinite(conf).all():
            raise SafelandError("the safety map confidence contains NaN or infinite values; check the model output")
    floor = spec.rank_floor
    ranks5 = ranks_on_five_levels(safety_map)
    confident = np.ones(score.shape, bool) if conf is None else conf >= spec.min_confidence
    known = ranks5 != IGNORE
    landable = known & (ranks5 >= floor) & confident
    core = known & (ranks5 >= SAFE_RANK) & confident if spec.mode == "emergency" else None
    rule = f"rank >= {RANK_NAMES[floor]}" + (f" and confidence >= {spec.min_confidence:g}" if conf is not None else "")
    return _Landable(score=score, conf=conf, ranks5=ranks5, landable=landable, core=core, rule=rule)


def _select_in_image(lm: _Landable, spec: LandingSpec, cam: Camera | None) -> SiteSelection:
    """Nadir camera, a plain m/px scale, or pixels only: selection runs on the map itself (constant GSD)."""
    h_px, w_px = lm.score.shape
    # Ground scale of the nadir map (m/px), or None for pixel-only selection.
    gsd_m = cam.altitude_m / cam.fx_px if cam is not None and cam.altitude_m is not None else spec.gsd_m
    radius_m = spec.radius_m(gsd_m)
    radius_px = radius_m / gsd_m if gsd_m is not None else spec.footprint_px / 2.0
    # A camera that maps pixels to ground metres (nadir: any altitude with f = altitude / gsd works).
    if cam is None:
        cam_ground = Camera.from_gsd(w_px, h_px, gsd_m) if gsd_m is not None else None
        nadir_xy = (w_px / 2.0, h_px / 2.0)  # the principal point convention of Camera.from_gsd / from_fov
    else:
        cam_ground = cam
        if cam.altitude_m is None:
            cam_ground = replace(cam, altitude_m=gsd_m * cam.fx_px) if gsd_m is not None else None
        nadir_xy = (cam.cx_px, cam.cy_px)
    raster = _Raster(landable=lm.landable, core=lm.core, score=lm.score, nadir_xy=nadir_xy, gsd_m=gsd_m)

    def place(c: _Candidate) -> _Placed:
        center_px = (float(c.x), float(c.y))
        center_m = None
        if cam_ground is not None:
            g = geo.image_to_ground(cam_ground, np.array([center_px]))[0]
            center_m = (float(g[0]), float(g[1]))
        return _Placed(center_px=center_px, region=disc_mask(lm.score.shape, center_px, radius_px),
                       radius_px=radius_px, ellipse_center_px=center_px, ellipse_px=(radius_px, radius_px, 0.0),
                       center_m=center_m, clearance_m=c.clearance * gsd_m if gsd_m is not None else None,
                       clearance_px=c.clearance)

    # the working raster is the image: the distance transform already guarantees every centre
    return _finish(lm, spec, raster, radius_px, radius_m, accept=lambda x, y: True, place=place, rectified=False)


def _select_on_ground(lm: _Landable, spec: LandingSpec, cam: Camera) -> SiteSelection:
    """Pitched camera: the map is rectified onto a north-up ground raster where the footprint is a disc."""
    h_px, w_px = lm.score.shape
    grid = geo.ground_grid_for(cam)
    h_ig = geo.img_from_ground(cam)
    h_img_from_grid = h_ig @ grid.ground_from_grid
    raster = _Raster(
        landable=geo.warp_to_grid(lm.landable, h_img_from_grid, grid, nearest=True, fill=0).astype(bool),
        core=None if lm.core is None else geo.warp_to_grid(lm.core, h_img_from_grid, grid, True, 0).astype(bool),
        score=geo.warp_to_grid(lm.score, h_img_from_grid, grid, nearest=False, fill=0.0),
        nadir_xy=tuple(grid.to_grid(np.zeros((1, 2)))[0]),
        gsd_m=grid.gsd_m)
    radius_m = spec.radius_m(None)
    radius_px = radius_m / grid.gsd_m
    regions: dict[tuple[int, int], tuple] = {}

    def accept(x: int, y: int) -> bool:
        c_m = grid.to_ground(np.array([[x, y]], float))[0]
        poly = geo.ground_to_image(cam, geo.circle_points(tuple(c_m), radius_m, 144))
        if not np.isfinite(poly).all():
            return False
        region = np.zeros(lm.score.shape, np.uint8)
        cv2.fillPoly(region, [np.round(poly * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
        region = region.astype(bool)
        # The polygon must lie inside the image and hold landable pixels only.
        if not region.any() or (poly < -0.5).any() or (poly[:, 0] > w_px - 0.5).any() \
                or (poly[:, 1] > h_px - 0.5).any() or not lm.landable[region].all():
            return False
        regions[(x, y)] = (c_m, region)
        return True

    def place(c: _Candidate) -> _Placed:
        c_m, region = regions[(c.x, c.y)]
        c_m = (float(c_m[0]), float(c_m[1]))
        center_px = tuple(float(v) for v in geo.ground_to_image(cam, np.array([c_m]))[0])
        e_center, ellipse = geo.projected_ellipse(h_ig, c_m, radius_m)
        r_px_img = math.sqrt(ellipse[0] * ellipse[1])  # equal-area radius: the image scale varies
        clear_m = c.clearance * grid.gsd_m
        return _Placed(center_px=center_px, region=region, radius_px=r_px_img,
                       ellipse_center_px=(float(e_center[0]), float(e_center[1])), ellipse_px=ellipse,
                       center_m=c_m, clearance_m=clear_m, clearance_px=clear_m * r_px_img / radius_m)

    return _finish(lm, spec, raster, radius_px, radius_m, accept=accept, place=place, rectified=True)


def _finish(lm: _Landable, spec: LandingSpec, raster: _Raster, radius_px: float, radius_m: float | None,
            accept: Callable[[int, int], bool], place: Callable[[_Candidate], _Placed],
            rectified: bool) -> SiteSelection:
    """Pick the sites on the working raster, place them in the image, and explain them (or the refusal)."""
    clear = clearance_px(raster.landable)
    largest_px = max(float(clear.max()), 0.0)
    largest_m = largest_px * raster.gsd_m if raster.gsd_m is not None else None
    sites: list[LandingSite] = []

    def make(refusal: str | None) -> SiteSelection:
        return SiteSelection(sites=sites, refusal=refusal, mode=spec.mode, min_rank=spec.rank_floor,
                             min_confidence=spec.min_confidence, required_radius_px=float(radius_px),
                             required_radius_m=radius_m, largest_safe_radius_px=largest_px,
                             largest_safe_radius_m=largest_m, landable_fraction=float(lm.landable.mean()),
                             gsd_m=raster.gsd_m, rectified=rectified, weights=spec.preference_weights)

    if not lm.landable.any():
        return make(f"no landable pixel: none of the {lm.score.size} map pixels has {lm.rule} (mode {spec.mode})")
    picked = _pick(raster, clear, radius_px, spec.preference_weights, spec.top_k, accept)
    if not picked:
        return make(_refusal(lm, spec, radius_px, radius_m, largest_px, largest_m))
    for i, c in enumerate(picked):
        sites.append(_site(lm, spec, c, place(c), radius_px, radius_m, f"rank {i + 1} of {len(picked)}"))
    return make(None)


def _refusal(lm: _Landable, spec: LandingSpec, radius_px: float, radius_m: float | None, largest_px: float,
             largest_m: float | None) -> str:
    if radius_m is not None and largest_m is not None:
        need = f"footprint {2 * radius_m:.2f} m" + (
            f" (aircraft {spec.footprint_m:g} m + 2 x {spec.margin_m:g} m margin)"
            if spec.footprint_m is not None and spec.margin_m > 0 else "")
        return f"largest safe disc {2 * largest_m:.2f} m < {need} ({lm.rule}, mode {spec.mode})"
    return (f"largest safe disc {2 * largest_px:.1f} px < footprint {2 * radius_px:.1f} px "
            f"({lm.rule}, mode {spec.mode})")


def _site(lm: _Landable, spec: LandingSpec, c: _Candidate, p: _Placed, radius_px: float, radius_m: float | None,
          rank_text: str) -> LandingSite:
    """The LandingSite for a placed candidate, with its statistics in the image and the reasons in words."""
    rr = lm.ranks5[p.region]
    lo, mean_rank = int(rr.min()), float(rr.mean())
    mean_conf = None if lm.conf is None else float(lm.conf[p.region].mean())
    mean_score = float(lm.score[p.region].mean())
    if lo < spec.rank_floor:  # cannot happen by construction; guard the one promise we never break
        raise AssertionError(f"site at {p.center_px} holds rank {lo} below the floor {spec.rank_floor}")
    unit = "m" if p.clearance_m is not None else "px"
    cval = p.clearance_m if p.clearance_m is not None else p.clearance_px
    rval = radius_m if p.clearance_m is not None else radius_px
    w = spec.preference_weights
    reasons = [f"clearance {cval:.2f} {unit} to the nearest non-landable pixel "
               f"({cval - rval:.2f} {unit} beyond the {rval:.2f} {unit} footprint radius)",
               f"mean safety score {mean_score:.3f} in the footprint, lowest rank {RANK_NAMES[lo]}, "
               f"mean rank {mean_rank:.2f}" + (f", mean confidence {mean_conf:.3f}" if mean_conf is not None else ""),
               f"{math.hypot(*p.center_m):.2f} m from the nadir point" if p.center_m is not None
               else f"{c.dist:.1f} px from the image centre"]
    if c.tier:
        reasons.append("footprint holds moderately safe ground (emergency): ranked after fully safe sites")
    reasons.append(f"{rank_text}: score {c.total:.3f} = {w['clearance']:.2f} x clearance {c.clear_term:.2f} + "
                   f"{w['safety']:.2f} x safety {c.safety_term:.2f} + {w['nadir']:.2f} x nadir {c.nadir_term:.2f}")
    return LandingSite(
        center_px=p.center_px, radius_px=float(p.radius_px), score=c.total, min_rank=lo, mean_rank=mean_rank,
        confidence=mean_conf, center_m=p.center_m, radius_m=radius_m, clearance_m=p.clearance_m,
        clearance_px=float(p.clearance_px), ellipse_px=p.ellipse_px, reasons=reasons,
        ellipse_center_px=p.ellipse_center_px)
