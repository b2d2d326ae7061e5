"""Dynamic safety maps (thesis Ch. 5): a static safety map plus a hazard corridor around each moving agent.

Each agent's corridor runs from its current position through its forecast positions. Its half-width grows from
the agent's radius r at the current position to r + z * sigma_i at forecast step i (sigma_i: the forecaster's
per-step error std, per axis), so a straight forecast gives the thesis' isosceles triangle and a curved one
bends it. Inside a corridor safety falls towards the path (score 0 on the path, 0.5 at the corridor's edge);
outside, it rises back from 0.5 to 1 over `falloff_px` (the thesis lets it rise with the distance to the
object; measured from the corridor's edge here, so the map has no step at the edge). The dynamic map keeps, pixel by
pixel, the lower of the static and the dynamic safety, and caps the ranks: corridors are very unsafe (0), the
falloff band at most moderately safe (2), so a nominal landing (safe / very safe ground only) also keeps
the band's clearance from every corridor.

    from safeland.dynamic.corridors import DynamicSafety
    dyn = DynamicSafety(gsd_m=0.05, frame_step=12)               # shipped forecaster + scene memory
    for frame, ids, centres_px in tracker_output:                    # 2.5 fps samples of a nadir video
        update = dyn.update(frame, static_map, ids, centres_px)      # .map: the dynamic SafetyMap
        choice = select_sites(update.map, LandingSpec(gsd_m=0.05))

Under a moving camera pass each frame's `safeland.dynamic.egomotion.CameraMotion` (what `EgoMotion.update` returns) as
`motion=`: past positions are kept in the reference frame's pixels (`LiveForecaster`), and the corridors are
drawn in the current image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.dynamic.forecast.predictors import Forecast
from safeland.types import SafetyMap

if TYPE_CHECKING:
    from safeland.dynamic.egomotion import CameraMotion

CORRIDOR_RANK = 0  # very unsafe: an agent is expected there within the horizon
FALLOFF_RANK = 2  # moderately safe at best: close to where an agent is expected
EDGE_SCORE = 0.5  # score at a corridor's edge


@dataclass
class DynamicUpdate:
    """What `DynamicSafety.update` returns: the dynamic map and the forecasts it was drawn from (map pixels)."""

    map: SafetyMap
    forecast: Forecast
    ids: np.ndarray


def _per_agent_sigma(sigma, n: int, steps: int) -> np.ndarray:
    if sigma is None:
        return np.zeros((n, steps))
    s = np.asarray(sigma, dtype=np.float64)
    s = np.broadcast_to(s if s.ndim == 2 else s[None], (n, steps))
    if not np.isfinite(s).all() or (s < 0).any():
        raise SafelandError("dynamic map: forecast sigma must be finite and >= 0")
    return s


def _check_agents(positions_px, paths_px, sigma_px) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = np.asarray(positions_px, dtype=np.float64).reshape(-1, 2)
    n = len(pos)
    paths = np.zeros((n, 0, 2)) if paths_px is None else np.asarray(paths_px, dtype=np.float64)
    if paths.ndim != 3 or paths.shape[0] != n or paths.shape[2] != 2:
        raise SafelandError(f"dynamic map: paths must be (N, T, 2) for the {n} agents, got shape {paths.shape}")
    if not (np.isfinite(pos).all() and np.isfinite(paths).all()):
        raise SafelandError("dynamic map: agent positions and paths must be finite")
    return pos, paths, _per_agent_sigma(sigma_px, n, paths.shape[1])


def corridors(shape: tuple[int, int], positions_px, paths_px=None, sigma_px=None, radius_px: float = 10.0,
              z: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Rasterise the agents' corridors.

    Args:
        shape: (H, W) of the map.
        positions_px: (N, 2) current centres (x, y) in map pixels.
        paths_px: (N, T, 2) forecast centres, or None for no forecast (a disc of `radius_px` per agent).
        sigma_px: per-step error std, (T,) or (N, T) px, or None (0).
        radius_px: the agents' body radius, px (> 0).
        z: corridor half-width in sigmas beyond the radius (2: about 86 % of a 2-D Gaussian's mass).

    Returns:
        (inside bool (H, W), path bool (H, W)): the union of the corridors, and the pixels of the paths.
    """
    if not (np.isfinite(radius_px) and radius_px > 0) or not (np.isfinite(z) and z >= 0):
        raise SafelandError(f"dynamic map: radius_px must be > 0 and z >= 0, got {radius_px}, {z}")
    h, w = int(shape[0]), int(shape[1])
    pos, paths, sigma = _check_agents(positions_px, paths_px, sigma_px)
    inside = np.zeros((h, w), np.uint8)
    path = np.zeros((h, w), np.uint8)
    angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], 1)
    for p0, pts, sig in zip(pos, paths, sigma):
        centres = np.vstack([p0[None], pts])
        radii = np.concatenate([[radius_px], radius_px + z * sig])
        discs = [c + r * ring for c, r in zip(centres, radii)]
        if len(discs) == 1:
            cv2.fillConvexPoly(inside, np.round(discs[0]).astype(np.int32), 1)
        for a, b in zip(discs[:-1], discs[1:]):  # the hull of two consecutive discs: one corridor segment
            hull = cv2.convexHull(np.round(np.vstack([a, b])).astype(np.int32))
            cv2.fillConvexPoly(inside, hull, 1)
        cv2.polylines(path, [np.round(centres).astype(np.int32).reshape(-1, 1, 2)], False, 1, 1)
        for x, y in np.round(centres).astype(int):  # a path that leaves the map still marks what is on it
            if 0 <= y < h and 0 <= x < w:
                path[y, x] = 1
    return inside.astype(bool), path.astype(bool) & inside.astype(bool)


def _distance(mask: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance of each True pixel to the nearest False one, float32, the same bits on every call.
    OpenCV's precise transform is exact up to its last bit, which varies with its thread split; a squared distance
    is an integer, so rounding it and taking numpy's correctly rounded square root removes that."""
    d = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.sqrt(np.rint(np.square(d)))


def dynamic_score(shape: tuple[int, int], positions_px, paths_px=None, sigma_px=None, radius_px: float = 10.0,
                  z: float = 2.0, falloff_px: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The agents' own safety map and rank cap (see the module docstring).

    Returns:
        (score float32 (H, W) in [0, 1], rank_cap uint8 (H, W): 0 in corridors, 2 in the falloff band, 4 beyond).
    """
    if not (np.isfinite(radius_px) and radius_px > 0):
        raise SafelandError(f"dynamic map: radius_px must be > 0, got {radius_px}")
    falloff = 2.0 * radius_px if falloff_px is None else float(falloff_px)
    if not (np.isfinite(falloff) and falloff > 0):
        raise SafelandError(f"dynamic map: falloff_px must be > 0, got {falloff_px}")
    h, w = int(shape[0]), int(shape[1])
    score = np.ones((h, w), np.float32)
    cap = np.full((h, w), 4, np.uint8)
    inside_full, path_full = corridors(shape, positions_px, paths_px, sigma_px, radius_px, z)
    rows, cols = np.flatnonzero(inside_full.any(axis=1)), np.flatnonzero(inside_full.any(axis=0))
    if not len(rows):
        return score, cap
    # Only pixels within the falloff of a corridor differ from (1, 4): work in the corridors' bounding box grown by
    # the falloff and a pixel. The distances there are those of the whole map: every corridor and path pixel lies
    # in the box, and the nearest non-corridor pixel of a corridor pixel is never beyond the box's first ring.
    m = int(np.ceil(falloff)) + 1
    win = (slice(max(0, rows[0] - m), min(h, rows[-1] + m + 1)), slice(max(0, cols[0] - m), min(w, cols[-1] + m + 1)))
    inside, path = inside_full[win], path_full[win]
    to_edge, outside = _distance(inside), _distance(~inside)
    if path.any():
        to_path = _distance(~path)
    else:  # every path point lies outside the map: the corridor's depth stands in for the path
        to_path = np.zeros(inside.shape, np.float32)
    frac = to_path / np.maximum(to_path + to_edge, 1e-6)
    s, c = score[win], cap[win]  # views: written in place
    s[inside] = EDGE_SCORE * frac[inside]
    band = ~inside & (outside < falloff)
    s[~inside] = np.minimum(1.0, EDGE_SCORE + (1 - EDGE_SCORE) * outside[~inside] / falloff)
    c[inside] = CORRIDOR_RANK
    c[band] = FALLOFF_RANK
    return score, cap


def apply_dynamic(static: SafetyMap, positions_px, paths_px=None, sigma_px=None, radius_px: float = 10.0,
                  z: float = 2.0, falloff_px: float | None = None) -> SafetyMap:
    """The static map with the agents' corridors: the lower score and rank of the two, pixel by pixel.

    Unknown static ranks (255) stay unknown; confidence is the static map's. Agents and paths are in the map's
    pixels (a map of another size than the image: scale them first). Works for 5-rank maps (`levels` 5).
    """
    if not isinstance(static, SafetyMap):
        raise SafelandError(f"apply_dynamic needs a SafetyMap, got {type(static).__name__}")
    if static.ranks is not None and static.levels != 5:
        raise SafelandError(f"apply_dynamic works on 5-rank maps, got levels={static.levels}")
    score, cap = dynamic_score(static.shape, positions_px, paths_px, sigma_px, radius_px, z, falloff_px)
    ranks = None
    if static.ranks is not None:
        r = static.ranks.astype(np.uint8)
        ranks = np.where(r == 255, r, np.minimum(r, cap)).astype(np.uint8)
    return SafetyMap(score=np.minimum(static.score, score), ranks=ranks, confidence=static.confidence, levels=5)


class DynamicSafety:
    """Frame-by-frame dynamic maps from a tracker's output: forecasts (`LiveForecaster`) drawn as corridors.

    Args:
        gsd_m: ground metres per map pixel (nadir map; the forecaster works in metres through it).
        frame_step: frame-id difference between successive updates (the forecaster's 2.5 fps sample).
        forecaster: a `LiveForecaster` (default: the shipped forecaster by class, `load_class_forecaster()`: the
            seq2seq ensemble and the shipped per-class networks, with its scene memory), or
            "current" for no forecast: each agent is a disc at its current position (the static-snapshot
            baseline).
        radius_m: the agents' body radius, metres.
        z: corridor half-width in forecast sigmas beyond the radius.
        falloff_m: width of the moderately-safe band outside the corridors, metres (default 2 radii).
    """

    def __init__(self, gsd_m: float, frame_step: int = 1, forecaster=None, radius_m: float = 0.5,
                 z: float = 2.0, falloff_m: float | None = None):
        if not (np.isfinite(gsd_m) and gsd_m > 0):
            raise SafelandError(f"dynamic map: gsd_m must be a positive number, got {gsd_m}")
        if not (np.isfinite(radius_m) and radius_m > 0):
            raise SafelandError(f"dynamic map: radius_m must be a positive number of metres, got {radius_m}")
        if forecaster is None:
            from safeland.dynamic.forecast.classes import load_class_forecaster
            from safeland.dynamic.forecast.live import LiveForecaster

            forecaster = LiveForecaster(load_class_forecaster(), gsd_m=gsd_m, frame_step=frame_step)
        unit = getattr(forecaster, "gsd_m", None)
        if unit is not None and not np.isclose(unit, gsd_m, rtol=1e-6):
            raise SafelandError(f"dynamic map: the forecaster takes positions at {unit} m per unit but the map has "
                                f"{gsd_m} m per pixel; build the LiveForecaster with gsd_m={gsd_m}")
        self.forecaster = forecaster
        self.gsd_m = float(gsd_m)
        self.radius_px = radius_m / self.gsd_m
        self.z = float(z)
        self.falloff_px = None if falloff_m is None else falloff_m / self.gsd_m

    def observe(self, frame: int, ids, centres_px, motion: CameraMotion | None = None, classes=None) -> Forecast:
        """Feed the agents seen at `frame` (ids (N,), centres (N, 2) in map pixels) to the forecaster and return
        their forecasts, without drawing a map (call it on every sample; `update` where a map is wanted).
        `motion`: the frame's camera motion (None: a static camera). `classes`: (N,) the agents' detector class
        names, for a forecaster by class (None: unknown, the default forecaster)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        centres = np.asarray(centres_px, dtype=np.float64).reshape(-1, 2)
        if isinstance(self.forecaster, str):
            if self.forecaster != "current":
                raise SafelandError(f"dynamic map: forecaster {self.forecaster!r} is unknown; use a LiveForecaster "
                                    "or 'current'")
            return Forecast(mean=np.zeros((len(ids), 0, 2)), sigma=None)
        kw = {} if classes is None else {"classes": list(classes)}
        if motion is None:
            return self.forecaster.update(frame, ids, centres, **kw)
        return self.forecaster.update(frame, ids, centres, H_ref_to_cur=motion.H_ref_to_cur,
                                      reference_index=motion.reference_index, **kw)

    def update(self, frame: int, static: SafetyMap, ids, centres_px,
               motion: CameraMotion | None = None) -> DynamicUpdate:
        """`observe`, then the dynamic map of `static` (a map of the current image, in the same pixels)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        centres = np.asarray(centres_px, dtype=np.float64).reshape(-1, 2)
        fc = self.observe(frame, ids, centres, motion)
        dyn = apply_dynamic(static, centres, fc.mean, fc.sigma, self.radius_px, self.z, self.falloff_px)
        return DynamicUpdate(map=dyn, forecast=fc, ids=ids)
