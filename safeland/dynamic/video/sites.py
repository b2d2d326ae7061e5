"""The landing site over a video: the one call of `select_sites`, and the hysteresis that keeps a site.

Hysteresis (`SiteKeeper`): the site chosen at one frame is carried into the next through the camera's
homography and kept while it stays acceptable (its whole footprint landable under the selection's rule, inside
the map). It is given up at once when it becomes unacceptable, and for another site only when that site's mean
safety score in its footprint beats the kept one's by `switch_margin` for `switch_frames` frames in a row. When
nothing is acceptable the answer is the selection's refusal, whose reason is in numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from safeland.dynamic.egomotion import map_points
from safeland.errors import SafelandError
from safeland.landing.geometry import image_to_ground
from safeland.landing.selection import SiteSelection, disc_mask, ranks_on_five_levels
from safeland.types import IGNORE, Camera, LandingSite, SafetyMap


# What happened to the site at a frame: kept; new (there was none); unacceptable (the kept one left the view or
# turned unsafe, or the camera motion was lost); better (another beat it long enough); best (no hysteresis: the
# best site of the frame, elsewhere); refused (no site).
EVENTS = ("kept", "new", "unacceptable", "better", "best", "refused")


def choose_sites(safety_map: SafetyMap, gsd_m: float, landing: dict) -> SiteSelection:
    """The one place the video pipeline calls `select_sites` (nadir map, `gsd_m` m per map pixel).

    `landing`: `LandingSpec` fields other than the ground scale (footprint_m, margin_m, mode, min_rank,
    min_confidence, top_k); None values take the library's defaults.
    """
    from safeland.landing import LandingSpec, select_sites

    fields = {k: v for k, v in landing.items() if v is not None}
    return select_sites(safety_map, LandingSpec(gsd_m=gsd_m, **fields))


@dataclass
class SiteDecision:
    """The site of one frame (map-grid pixels), or the refusal with its reason."""

    site: LandingSite | None
    refusal: str | None
    switched: bool  # a new site was taken at this frame (the first site counts)
    score: float  # mean safety score in the footprint of the site (NaN without a site)
    event: str = "kept"  # see EVENTS


def _footprint(shape, center, radius) -> np.ndarray | None:
    x, y = center
    h, w = shape
    if not (np.isfinite(x) and np.isfinite(y)) or x - radius < -0.5 or y - radius < -0.5 \
            or x + radius > w - 0.5 or y + radius > h - 0.5:
        return None
    return disc_mask(shape, (float(x), float(y)), radius)


class SiteKeeper:
    """Site hysteresis over frames (see the module docstring).

    Args:
        hysteresis: False = take the selection's best site at every frame (the baseline).
        switch_margin: how much higher (mean safety score, 0..1) another site must score to replace the kept one.
        switch_frames: for how many frames in a row it must do so.
    """

    def __init__(self, hysteresis: bool = True, switch_margin: float = 0.1, switch_frames: int = 5):
        if not (0 <= switch_margin <= 1) or int(switch_frames) < 1:
            raise SafelandError(f"site hysteresis: switch_margin must be in [0, 1] and switch_frames >= 1, got "
                                f"{switch_margin}, {switch_frames}")
        self.hysteresis, self.margin, self.frames = bool(hysteresis), float(switch_margin), int(switch_frames)
        self.site: LandingSite | None = None
        self._better = 0
        self.switches = 0

    def reset(self) -> None:
        self.site, self._better = None, 0

    def update(self, selection: SiteSelection, safety_map: SafetyMap, H_prev_to_cur: np.ndarray | None) -> SiteDecision:
        """This frame's decision from its selection and map. `H_prev_to_cur` carries the kept site (map grid
        pixels); None = the camera motion is unknown, and the kept site is dropped."""
        had = self.site is not None
        kept = self._carry(H_prev_to_cur, selection, safety_map) if had else None
        best = selection.best
        if kept is not None and self.hysteresis:
            kept_score = self._score(safety_map, kept)
            if best is not None and np.hypot(*np.subtract(best.center_px, kept.center_px)) > kept.radius_px \
                    and self._score(safety_map, best) > kept_score + self.margin:
                self._better += 1
            else:
                self._better = 0
            if self._better < self.frames:
                self.site = kept
                return SiteDecision(kept, None, False, kept_score, "kept")
        if best is None:
            self.reset()
            return SiteDecision(None, selection.refusal or "no site", False, float("nan"), "refused")
        switched = kept is None or np.hypot(*np.subtract(best.center_px, kept.center_px)) > best.radius_px
        if not switched:
            event = "kept"
        elif not had:
            event = "new"
        elif kept is None:
            event = "unacceptable"
        else:
            event = "better" if self.hysteresis else "best"
        self.switches += int(switched)
        self.site, self._better = best, 0
        return SiteDecision(best, None, switched, self._score(safety_map, best), event)

    @staticmethod
    def _score(safety_map: SafetyMap, site: LandingSite) -> float:
        region = disc_mask(safety_map.shape, site.center_px, site.radius_px)
        return float(safety_map.score[region].mean()) if region.any() else float("nan")

    def _carry(self, H, selection: SiteSelection, safety_map: SafetyMap) -> LandingSite | None:
        """The kept site in this frame, with its statistics here, or None when it is no longer acceptable."""
        if H is None:
            return None
        center = map_points(np.asarray(H, np.float64), np.asarray([self.site.center_px], np.float64))[0]
        radius = selection.required_radius_px  # the rule of this frame (the footprint does not change)
        region = _footprint(safety_map.shape, center, radius)
        if region is None or not region.any():
            return None
        ranks = ranks_on_five_levels(safety_map)[region]
        conf = None if safety_map.confidence is None else safety_map.confidence[region]
        if (ranks == IGNORE).any() or ranks.min() < selection.min_rank:
            return None
        if conf is not None and conf.min() < selection.min_confidence:
            return None
        gsd = selection.gsd_m
        h, w = safety_map.shape
        c_m = None
        if gsd is not None:  # as select_sites places a nadir map's pixels on the ground
            g = image_to_ground(Camera.from_gsd(w, h, gsd), np.asarray([center], np.float64))[0]
            c_m = (float(g[0]), float(g[1]))
        return replace(self.site, center_px=(float(center[0]), float(center[1])), radius_px=float(radius),
                       min_rank=int(ranks.min()), mean_rank=float(ranks.mean()),
                       confidence=None if conf is None else float(conf.mean()), center_m=c_m,
                       ellipse_px=(float(radius), float(radius), 0.0),
                       ellipse_center_px=(float(center[0]), float(center[1])),
                       reasons=[f"kept from the previous frame: footprint still landable (lowest rank "
                                f"{int(ranks.min())}, rule rank >= {selection.min_rank})"])
