"""Landing-site selection: a SafetyMap (+ camera) -> ranked, distinct LandingSites, or a refusal with numbers.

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

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.landing import geometry as geo
from safeland.types import IGNORE, RANK_NAMES, Camera, LandingSite, SafetyMap

MODES = ("nominal", "emergency", "threshold")
MODE_MIN_RANK = {"nominal": 3, "emergency": 2}
DEFAULT_WEIGHTS = {"clearance": 0.4, "safety": 0.4, "nadir": 0.2}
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

def _positive(name: str, value, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SafelandError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        kind = "a non-negative" if allow_zero else "a positive"
        raise SafelandError(f"{name} must be {kind} finite number, got {value!r}")
    return v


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
    return np.where(mask, dt - 0.5, -1.0).astype(np.float32)


def disc_offsets(radius_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Integer (dy, dx) offsets of the pixel centres within `radius_px` of the origin."""
    r_int = int(math.floor(radius_px))
    dy, dx = np.mgrid[-r_int:r_int + 1, -r_int:r_int + 1]
    keep = dx * dx + dy * dy <= radius_px * radius_px + 1e-9
    return dy[keep], dx[keep]


def disc_mask(shape: tuple[int, int], center_px: tuple[float, float], radius_px: float) -> np.ndarray:
    """bool (H, W): pixel centres within `radius_px` of `center_px` (x, y)."""
    h, w = shape
    ys, xs = np.ogrid[:h, :w]
    return (xs - center_px[0]) ** 2 + (ys - center_px[1]) ** 2 <= radius_px * radius_px + 1e-9


def _mean_in_disc(values: np.ndarray, radius_px: float) -> np.ndarray:
    dy, dx = disc_offsets(radius_px)
    r_int = int(math.floor(radius_px))
    kernel = np.zeros((2 * r_int + 1, 2 * r_int + 1), np.float32)
    kernel[dy + r_int, dx + r_int] = 1.0
    kernel /= kernel.sum()
    return cv2.filter2D(values.astype(np.float32), -1, kernel, borderType=cv2.BORDER_CONSTANT)


def _weights(weights: dict | None) -> dict[str, float]:
    w = dict(DEFAULT_WEIGHTS)
    if weights:
        unknown = set(weights) - set(DEFAULT_WEIGHTS)
        if unknown:
            raise SafelandError(f"unknown site weight(s) {sorted(unknown)}; use {sorted(DEFAULT_WEIGHTS)}")
        for k, v in weights.items():
            w[k] = _positive(f"weight '{k}'", v, allow_zero=True)
    total = sum(w.values())
    if total <= 0:
        raise SafelandError("the site weights sum to 0; give at least one positive weight")
    return {k: v / total for k, v in w.items()}


@dataclass
class _Raster:
    """Arrays selection runs on (the map itself, or its rectification onto the ground)."""

    landable: np.ndarray      # bool (h, w)
    core: np.ndarray | None   # bool (h, w): rank >= safe and confident (emergency tiering), None otherwise
    score: np.ndarray         # float32 (h, w) in [0, 1]
    nadir_xy: tuple[float, float]
    res_m: float | None


def _pick(raster: _Raster, clear: np.ndarray, radius_px: float, weights: dict[str, float], top_k: int,
          accept) -> list[dict]:
    """Feasible centres scored and thinned by NMS; `accept(x, y)` re-checks each one in the image.

    `clear` is `clearance_px(raster.landable)`, float32 (h, w).
    """
    feasible = clear >= radius_px
    if not feasible.any():
        return []
    h, w = clear.shape
    clear_term = np.clip((clear - radius_px) / radius_px, 0.0, 1.0)
    safety_term = _mean_in_disc(raster.score, radius_px)
    ys, xs = np.mgrid[:h, :w]
    nx, ny = raster.nadir_xy
    dist = np.hypot(xs - nx, ys - ny)
    corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], dtype=np.float64)
    d_ref = max(float(np.hypot(corners[:, 0] - nx, corners[:, 1] - ny).max()), 1e-9)
    nadir_term = 1.0 - np.clip(dist / d_ref, 0.0, 1.0)
    total = (weights["clearance"] * clear_term + weights["safety"] * safety_term
             + weights["nadir"] * nadir_term).astype(np.float64)
    tier = np.zeros((h, w), np.int8)
    if raster.core is not None:
        tier = (clearance_px(raster.core) < radius_px).astype(np.int8)
    key = np.where(feasible, total - 2.0 * tier, -np.inf)

    picked: list[dict] = []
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
            picked.append({"x": x, "y": y, "clearance": float(clear[y, x]), "total": float(total[y, x]),
                           "tier": int(tier[y, x]), "terms": (float(clear_term[y, x]), float(safety_term[y, x]),
                                                             float(nadir_term[y, x])),
                           "dist": float(dist[y, x])})
        else:
            failures += 1
            key[y0:y1, x0:x1][d2 <= radius_px * radius_px] = -np.inf
            if failures > _MAX_RECHECK_FAILURES:
                break
    return picked


# ----------------------------------------------------------------------------------------------- main API

def select_sites(safety_map: SafetyMap, camera: Camera | None = None, footprint_m: float | None = None,
                 footprint_px: float | None = None, margin_m: float = 0.0, mode: str = "nominal",
                 min_rank: int | None = None, min_confidence: float = 0.5, top_k: int = 3,
                 weights: dict[str, float] | None = None, gsd_m: float | None = None) -> SiteSelection:
    """Choose up to `top_k` distinct landing sites on a safety map, or refuse with the reason in numbers.

    Args:
        safety_map: the map; `score` float32 (H, W) in [0, 1], `ranks` uint8 (H, W) (255 = unknown) or None,
            `confidence` float32 (H, W) in [0, 1] or None.
        camera: pinhole camera of the image the map was made from (rescaled to the map size if it differs).
            With `altitude_m` it gives the ground scale; with `pitch_deg` > 0 selection runs on the ground plane.
        footprint_m: the aircraft's footprint diameter on the ground, metres (rotor tip to rotor tip).
            Needs a ground scale (camera altitude or `gsd_m`).
        footprint_px: alternatively, the footprint diameter in map pixels (nadir maps only).
        margin_m: extra clearance added on every side of the footprint, metres (needs a ground scale).
        mode: "nominal" (ranks safe / very safe), "emergency" (moderately safe allowed, ranked lower) or
            "threshold" (ranks >= `min_rank`).
        min_rank: lowest landable rank on the 0..4 scale, for mode="threshold" only.
        min_confidence: pixels whose confidence is below this, in [0, 1], count as unsafe.
        top_k: the most sites to return (>= 1).
        weights: preference weights {"clearance", "safety", "nadir"} (normalised to sum 1); defaults 0.4/0.4/0.2.
        gsd_m: metres per pixel of a nadir map, when no camera altitude is given.

    Returns:
        A SiteSelection: sites best first, or no site and `refusal` saying why (never a site on unsafe ground).

    Raises:
        SafelandError: invalid arguments or a map with NaN / infinite values.
    """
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
    if mode not in MODES:
        raise SafelandError(f"--mode must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "threshold":
        if min_rank is None:
            raise SafelandError("mode 'threshold' needs --min-rank (0..4, e.g. 3 = safe)")
        if not (isinstance(min_rank, (int, np.integer)) and 0 <= int(min_rank) <= 4):
            raise SafelandError(f"--min-rank must be an integer rank 0..4, got {min_rank!r}")
        rank_floor = int(min_rank)
    else:
        if min_rank is not None:
            raise SafelandError(f"--min-rank is only used with --mode threshold (mode {mode!r} fixes it)")
        rank_floor = MODE_MIN_RANK[mode]
    min_confidence = _positive("--min-confidence", min_confidence, allow_zero=True)
    if min_confidence > 1:
        raise SafelandError(f"--min-confidence must be in [0, 1], got {min_confidence}")
    if isinstance(top_k, bool) or not isinstance(top_k, (int, np.integer)) or top_k < 1:
        raise SafelandError(f"--top-k must be a positive integer, got {top_k!r}")
    w = _weights(weights)
    margin_m = _positive("--margin-m", margin_m, allow_zero=True)
    if (footprint_m is None) == (footprint_px is None):
        raise SafelandError("give exactly one of --footprint-m (metres) or --footprint-px (pixels)")

    h_px, w_px = score.shape
    cam = geo.camera_for_shape(camera, score.shape) if camera is not None else None
    if gsd_m is not None:
        gsd_m = _positive("--gsd-m", gsd_m)
        if cam is not None and cam.altitude_m is not None:
            raise SafelandError("give either the camera altitude or --gsd-m, not both")
        if cam is not None and cam.pitch_deg > 0:
            raise SafelandError("--gsd-m describes a nadir camera; with --pitch-deg give --altitude-m instead")
    pitched = cam is not None and (cam.pitch_deg > 0 or abs(cam.fx_px - cam.fy_px) > 1e-6 * cam.fx_px)
    if pitched and cam.altitude_m is None:
        raise SafelandError("a pitched camera needs --altitude-m to place the footprint on the ground")

    # Ground scale of a nadir map (m/px), or None for pixel-only selection.
    if pitched:
        scale_m = None
    elif cam is not None and cam.altitude_m is not None:
        scale_m = cam.altitude_m / cam.fx_px
    else:
        scale_m = gsd_m
    if footprint_m is not None:
        footprint_m = _positive("--footprint-m", footprint_m)
        if not pitched and scale_m is None:
            raise SafelandError("--footprint-m needs a ground scale: pass --gsd-m, or --altitude-m with --fov-deg, "
                                "or give --footprint-px instead")
        radius_m = footprint_m / 2.0 + margin_m
    else:
        footprint_px = _positive("--footprint-px", footprint_px)
        if pitched:
            raise SafelandError("--footprint-px is ambiguous for a pitched camera (the scale varies across the "
                                "image); give --footprint-m and --altitude-m")
        if margin_m > 0 and scale_m is None:
            raise SafelandError("--margin-m needs a ground scale (--gsd-m or --altitude-m with --fov-deg); "
                                "include the margin in --footprint-px instead")
        radius_m = (footprint_px / 2.0) * scale_m + margin_m if scale_m is not None else None

    # Landable mask in the image.
    ranks5 = ranks_on_five_levels(safety_map)
    confident = np.ones(score.shape, bool) if conf is None else conf >= min_confidence
    known = ranks5 != IGNORE
    landable = known & (ranks5 >= rank_floor) & confident
    core = known & (ranks5 >= SAFE_RANK) & confident if (mode == "emergency") else None
    landable_fraction = float(landable.mean())

    rule = (f"rank >= {RANK_NAMES[rank_floor]}" + (f" and confidence >= {min_confidence:g}" if conf is not None
                                                   else ""))

    def image_stats(region: np.ndarray) -> tuple[int, float, float | None, float]:
        rr = ranks5[region]
        return (int(rr.min()), float(rr.mean()), None if conf is None else float(conf[region].mean()),
                float(score[region].mean()))

    sites: list[LandingSite] = []
    if pitched:
        grid = geo.ground_grid_for(cam)
        h_ig = geo.img_from_ground(cam)
        h_img_from_grid = h_ig @ grid.ground_from_grid
        raster = _Raster(
            landable=geo.warp_to_grid(landable, h_img_from_grid, grid, nearest=True, fill=0).astype(bool),
            core=None if core is None else geo.warp_to_grid(core, h_img_from_grid, grid, True, 0).astype(bool),
            score=geo.warp_to_grid(score, h_img_from_grid, grid, nearest=False, fill=0.0),
            nadir_xy=tuple(grid.to_grid(np.zeros((1, 2)))[0]),
            res_m=grid.res_m)
        radius_px = radius_m / grid.res_m
        regions: dict[tuple[int, int], tuple] = {}

        def accept(x: int, y: int) -> bool:
            c_m = grid.to_ground(np.array([[x, y]], float))[0]
            poly = geo.ground_to_image(cam, geo.circle_points(tuple(c_m), radius_m, 144))
            if not np.isfinite(poly).all():
                return False
            region = np.zeros(score.shape, np.uint8)
            cv2.fillPoly(region, [np.round(poly * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
            region = region.astype(bool)
            # The polygon must lie inside the image and hold landable pixels only.
            if not region.any() or (poly < -0.5).any() or (poly[:, 0] > w_px - 0.5).any() \
                    or (poly[:, 1] > h_px - 0.5).any() or not landable[region].all():
                return False
            regions[(x, y)] = (c_m, region)
            return True
    else:
        if scale_m is not None:
            radius_px = radius_m / scale_m
        else:
            radius_px = footprint_px / 2.0
        # A camera that maps pixels to ground metres (nadir: any altitude with f = altitude / gsd works).
        if cam is None:
            cam_ground = Camera.from_gsd(w_px, h_px, scale_m) if scale_m is not None else None
            nadir_xy = (w_px / 2.0, h_px / 2.0)  # the principal point convention of Camera.from_gsd / from_fov
        else:
            cam_ground = cam
            if cam.altitude_m is None:
                cam_ground = replace(cam, altitude_m=scale_m * cam.fx_px) if scale_m is not None else None
            nadir_xy = (cam.cx_px, cam.cy_px)
        raster = _Raster(landable=landable, core=core, score=score, nadir_xy=nadir_xy, res_m=scale_m)

        def accept(x: int, y: int) -> bool:
            return True  # the working raster is the image: the distance transform already guarantees it

    clear = clearance_px(raster.landable)
    clear_max_px = float(clear.max())
    largest_px = max(clear_max_px, 0.0)
    res = raster.res_m
    largest_m = largest_px * res if res is not None else None

    def make(refusal: str | None) -> SiteSelection:
        return SiteSelection(sites=sites, refusal=refusal, mode=mode, min_rank=rank_floor,
                             min_confidence=min_confidence, required_radius_px=float(radius_px),
                             required_radius_m=radius_m, largest_safe_radius_px=largest_px,
                             largest_safe_radius_m=largest_m, landable_fraction=landable_fraction,
                             gsd_m=res, rectified=pitched, weights=w)

    if not landable.any():
        return make(f"no landable pixel: none of the {score.size} map pixels has {rule} (mode {mode})")

    picked = _pick(raster, clear, radius_px, w, top_k, accept)
    if not picked:
        if radius_m is not None and largest_m is not None:
            need = (f"footprint {2 * radius_m:.2f} m" + (f" (aircraft {footprint_m:g} m + 2 x {margin_m:g} m margin)"
                                                          if footprint_m is not None and margin_m > 0 else ""))
            return make(f"largest safe disc {2 * largest_m:.2f} m < {need} ({rule}, mode {mode})")
        return make(f"largest safe disc {2 * largest_px:.1f} px < footprint {2 * radius_px:.1f} px "
                    f"({rule}, mode {mode})")

    for i, p in enumerate(picked):
        x, y = p["x"], p["y"]
        ct, st, nt = p["terms"]
        if pitched:
            c_m, region = regions[(x, y)]
            c_m = (float(c_m[0]), float(c_m[1]))
            center_px = tuple(float(v) for v in geo.ground_to_image(cam, np.array([c_m]))[0])
            e_center, ellipse = geo.projected_ellipse(h_ig, c_m, radius_m)
            r_px_img = math.sqrt(ellipse[0] * ellipse[1])  # equal-area radius: the image scale varies
            clear_m = p["clearance"] * res
            clear_px_img = clear_m * r_px_img / radius_m
        else:
            center_px = (float(x), float(y))
            region = disc_mask(score.shape, center_px, radius_px)
            r_px_img = radius_px
            e_center, ellipse = center_px, (radius_px, radius_px, 0.0)
            c_m = None
            if cam_ground is not None:
                g = geo.image_to_ground(cam_ground, np.array([center_px]))[0]
                c_m = (float(g[0]), float(g[1]))
            clear_m = p["clearance"] * res if res is not None else None
            clear_px_img = p["clearance"]
        lo, mean_rank, mean_conf, mean_score = image_stats(region)
        if lo < rank_floor:  # cannot happen by construction; guard the one promise we never break
            raise AssertionError(f"site at {center_px} holds rank {lo} below the floor {rank_floor}")
        reasons = []
        unit = "m" if clear_m is not None else "px"
        cval = clear_m if clear_m is not None else clear_px_img
        rval = radius_m if clear_m is not None else radius_px
        reasons.append(f"clearance {cval:.2f} {unit} to the nearest non-landable pixel "
                       f"({cval - rval:.2f} {unit} beyond the {rval:.2f} {unit} footprint radius)")
        reasons.append(f"mean safety score {mean_score:.3f} in the footprint, lowest rank {RANK_NAMES[lo]}, "
                       f"mean rank {mean_rank:.2f}" + (f", mean confidence {mean_conf:.3f}" if mean_conf is not None
                                                      else ""))
        if c_m is not None:
            reasons.append(f"{math.hypot(*c_m):.2f} m from the nadir point")
        else:
            reasons.append(f"{p['dist']:.1f} px from the image centre")
        if p["tier"]:
            reasons.append("footprint holds moderately safe ground (emergency): ranked after fully safe sites")
        reasons.append(f"rank {i + 1} of {len(picked)}: score {p['total']:.3f} = {w['clearance']:.2f} x clearance "
                       f"{ct:.2f} + {w['safety']:.2f} x safety {st:.2f} + {w['nadir']:.2f} x nadir {nt:.2f}")
        sites.append(LandingSite(
            center_px=center_px, radius_px=float(r_px_img), score=p["total"], min_rank=lo, mean_rank=mean_rank,
            confidence=mean_conf, center_m=c_m, radius_m=radius_m, clearance_m=clear_m,
            clearance_px=float(clear_px_img), ellipse_px=ellipse, reasons=reasons,
            ellipse_center_px=(float(e_center[0]), float(e_center[1]))))
    return make(None)
