"""`LandingSpec`: what a landing needs (aircraft footprint, margin, ground scale, rule, how many sites), checked once.

One meaning of the footprint everywhere (library, `safeland map --sites`, `safeland evaluate-landing`, the demo):
`footprint_m` is the aircraft's diameter (rotor tip to rotor tip) and `margin_m` is clearance added on every
side, so the landing disc has radius `footprint_m / 2 + margin_m`. The shared default is a 0.5 m aircraft with
a 0.5 m margin: a 1.5 m disc (75 px at the shared datasets' ~0.02 m/px). `footprint_px` is the alternative for
maps without a ground scale: the aircraft's diameter in map pixels; a metric margin cannot be added there, so
it must be included in `footprint_px` (the margin then defaults to 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from safeland.errors import SafelandError
from safeland.io import MAX_IMAGE_PIXELS
from safeland.types import MAX_ALTITUDE_M, MAX_GSD_M, MIN_GSD_M, Camera, check_gsd, in_range

MODES = ("nominal", "emergency", "threshold")
MODE_MIN_RANK = {"nominal": 3, "emergency": 2}
DEFAULT_WEIGHTS = {"clearance": 0.4, "safety": 0.4, "nadir": 0.2}
DEFAULT_FOOTPRINT_M = 0.5  # a small multirotor, rotor tip to rotor tip
DEFAULT_MARGIN_M = 0.5
# Physical ranges (issue 32; reasons in docs/landing.md and docs/reliability.md, "Physical ranges").
MAX_FOOTPRINT_M = 100.0  # the widest drones span 20-40 m; 100 m leaves room, and 1e308 is refused
MAX_MARGIN_M = 100.0
MAX_TOP_K = 100  # each site is one argmax over the whole map; a pilot or autopilot weighs a handful
# The landing disc (margin included) must cover at least a 3 x 3 block of map pixels: the pixel below the centre and
# its 8 neighbours (a disc 3 px across holds their 9 centres), so an obstacle beside the centre is always seen. A
# smaller disc is one pixel, which says nothing about the ground around it.
MIN_FOOTPRINT_PX = 3.0
MAX_FOOTPRINT_PX = float(math.isqrt(MAX_IMAGE_PIXELS))  # 16000: a wider disc fits no map safeland reads


def positive(name: str, value, allow_zero: bool = False) -> float:
    """`value` as a finite float > 0 (>= 0 with `allow_zero`), else a SafelandError naming `name`."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SafelandError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        kind = "a non-negative" if allow_zero else "a positive"
        raise SafelandError(f"{name} must be {kind} finite number, got {value!r}")
    return v


def is_pitched(camera: Camera | None) -> bool:
    """True when the ground scale varies across the image (pitched or anisotropic camera)."""
    return camera is not None and (camera.pitch_deg > 0 or abs(camera.fx_px - camera.fy_px) > 1e-6 * camera.fx_px)


def _normalised_weights(weights: Mapping[str, float] | None) -> dict[str, float]:
    w = dict(DEFAULT_WEIGHTS)
    if weights:
        unknown = set(weights) - set(DEFAULT_WEIGHTS)
        if unknown:
            raise SafelandError(f"unknown site weight(s) {sorted(unknown)}; use {sorted(DEFAULT_WEIGHTS)}")
        for k, v in weights.items():
            w[k] = positive(f"weight '{k}'", v, allow_zero=True)
    top = max(w.values())
    if top <= 0:
        raise SafelandError("the site weights sum to 0; give at least one positive weight")
    w = {k: v / top for k, v in w.items()}  # first by the largest: weights near 1e308 would sum to infinity
    total = sum(w.values())
    return {k: v / total for k, v in w.items()}


@dataclass(frozen=True)
class LandingSpec:
    """What `select_sites` needs besides the map; every field is checked once, here.

    Physical ranges (issue 32, docs/landing.md): the landing disc, margin included, must be `MIN_FOOTPRINT_PX` (3)
    to `MAX_FOOTPRINT_PX` (16000) pixels across at the spec's ground scale (`scale_m_per_px`, which must lie in
    [`MIN_GSD_M`, `MAX_GSD_M`] = [0.001, 5] m per pixel); `check_footprint_px` checks another scale.

    Attributes:
        footprint_m: aircraft diameter on the ground, metres, in (0, 100]. Default `DEFAULT_FOOTPRINT_M` when a
            ground scale is known and `footprint_px` is not given. Needs a ground scale (`gsd_m` or a camera altitude).
        footprint_px: instead, the aircraft diameter in map pixels (nadir maps only), in (0, 16000].
        margin_m: clearance added on every side of the footprint, metres, in [0, 100]. Default `DEFAULT_MARGIN_M`
            where a ground scale is known, 0 for a pixel footprint without one (include the margin in `footprint_px`).
        gsd_m: metres per map pixel of a nadir map, when the camera altitude is not given; in [0.001, 5].
        camera: pinhole camera of the image the map was made from (rescaled to the map size if it differs).
            With `altitude_m` it gives the ground scale (at the image centre in [0.001, 5] m per pixel); with
            `pitch_deg` > 0 selection runs on the ground plane.
        mode: "nominal" (ranks safe / very safe), "emergency" (moderately safe allowed, ranked lower) or
            "threshold" (ranks >= `min_rank`).
        min_rank: lowest landable rank on the 0..4 scale, for mode="threshold" only.
        min_confidence: pixels whose confidence is below this, in [0, 1], count as unsafe.
        top_k: the most sites to return, 1 to `MAX_TOP_K` (100).
        weights: preference weights {"clearance", "safety", "nadir"}, any scale (defaults 0.4 / 0.4 / 0.2);
            `preference_weights` holds them normalised to sum 1.

    Raises:
        SafelandError: naming the parameter, for any invalid or inconsistent field.
    """

    footprint_m: float | None = None
    footprint_px: float | None = None
    margin_m: float | None = None
    gsd_m: float | None = None
    camera: Camera | None = None
    mode: str = "nominal"
    min_rank: int | None = None
    min_confidence: float = 0.5
    top_k: int = 3
    weights: Mapping[str, float] | None = field(default=None)

    def __post_init__(self) -> None:
        set_ = object.__setattr__.__get__(self)  # frozen: normalised values are written once, here
        self._check_rule()
        set_("min_confidence", positive("min_confidence", self.min_confidence, allow_zero=True))
        if self.min_confidence > 1:
            raise SafelandError(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if isinstance(self.top_k, bool) or not isinstance(self.top_k, (int, np.integer)) or not \
                1 <= self.top_k <= MAX_TOP_K:
            raise SafelandError(f"top_k must be a positive integer, at most {MAX_TOP_K} (each site is a search of the "
                                f"whole map), got {self.top_k!r}")
        set_("top_k", int(self.top_k))
        set_("_weights", _normalised_weights(self.weights))  # not a field: `replace` normalises afresh
        self._check_scale()
        self._check_footprint(set_)
        self.check_footprint_px(self.scale_m_per_px)

    def _check_rule(self) -> None:
        if self.mode not in MODES:
            raise SafelandError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.mode == "threshold":
            if self.min_rank is None:
                raise SafelandError("mode 'threshold' needs min_rank (0..4, e.g. 3 = safe)")
            if not (isinstance(self.min_rank, (int, np.integer)) and 0 <= int(self.min_rank) <= 4):
                raise SafelandError(f"min_rank must be an integer rank 0..4, got {self.min_rank!r}")
        elif self.min_rank is not None:
            raise SafelandError(f"min_rank is only used with mode 'threshold' (mode {self.mode!r} fixes it)")

    def _check_scale(self) -> None:
        cam = self.camera
        if cam is not None and not isinstance(cam, Camera):
            raise SafelandError(f"camera must be a safeland.types.Camera, got {type(cam).__name__}")
        if self.gsd_m is not None:
            object.__setattr__(self, "gsd_m", check_gsd("gsd_m", self.gsd_m))
            if cam is not None and cam.altitude_m is not None:
                raise SafelandError("give either the camera altitude or gsd_m, not both")
            if cam is not None and cam.pitch_deg > 0:
                raise SafelandError("gsd_m describes a nadir camera; for a pitched camera give its altitude_m instead")
            if cam is not None and self.gsd_m * cam.fx_px > MAX_ALTITUDE_M:  # select_sites puts it that high
                raise SafelandError(f"gsd_m = {self.gsd_m:g} m per pixel with this camera (fx_px = {cam.fx_px:.1f}) "
                                    f"puts it at altitude {self.gsd_m * cam.fx_px:.0f} m, above {MAX_ALTITUDE_M:g} m "
                                    "(a drone camera's height above the ground): check gsd_m and the camera")
        if is_pitched(cam) and cam.altitude_m is None:
            raise SafelandError("a pitched camera needs altitude_m to place the footprint on the ground")
        if cam is not None and cam.altitude_m is not None and not MIN_GSD_M <= cam.gsd_m() <= MAX_GSD_M:
            how = "altitude_m / fx_px" if cam.pitch_deg == 0 else "altitude_m / cos(pitch_deg) / fx_px"
            raise SafelandError(f"the camera's ground resolution at the image centre, {how} = {cam.gsd_m():.4g} m per "
                                f"pixel, is outside [{MIN_GSD_M:g}, {MAX_GSD_M:g}] m per pixel (the ground resolution "
                                "of a drone camera): check altitude_m, hfov_deg and pitch_deg")

    def _check_footprint(self, set_) -> None:
        metric = self.has_ground_scale
        if self.footprint_m is not None and self.footprint_px is not None:
            raise SafelandError("give exactly one of footprint_m (metres) or footprint_px (pixels)")
        if self.footprint_px is not None:
            set_("footprint_px", in_range("footprint_px", self.footprint_px, 0.0, MAX_FOOTPRINT_PX,
                                          "a positive number of map pixels", lo_open=True,
                                          why="the side of the largest image safeland reads"))
            if self.pitched:
                raise SafelandError("footprint_px is ambiguous for a pitched camera (the scale varies across the "
                                    "image); give footprint_m and the camera's altitude_m")
        else:
            if self.footprint_m is None and not metric:
                raise SafelandError("the footprint needs a ground scale: give gsd_m or a camera with altitude_m "
                                    f"(for footprint_m, default {DEFAULT_FOOTPRINT_M} m), or footprint_px")
            set_("footprint_m", in_range("footprint_m", DEFAULT_FOOTPRINT_M if self.footprint_m is None
                                         else self.footprint_m, 0.0, MAX_FOOTPRINT_M, "a positive number of metres",
                                         lo_open=True, why="an aircraft's diameter"))
            if not metric:
                raise SafelandError("footprint_m needs a ground scale: give gsd_m or a camera with altitude_m, "
                                    "or footprint_px instead")
        if self.margin_m is None:
            set_("margin_m", DEFAULT_MARGIN_M if metric else 0.0)
        set_("margin_m", in_range("margin_m", self.margin_m, 0.0, MAX_MARGIN_M, "a number of metres",
                                  why="the clearance around an aircraft"))
        if self.margin_m > 0 and not metric:
            raise SafelandError("margin_m needs a ground scale (gsd_m or a camera with altitude_m); include the "
                                "margin in footprint_px instead")

    # ------------------------------------------------------------------------------------------ derived

    @property
    def pitched(self) -> bool:
        """True when selection runs on a ground-plane raster (pitched or anisotropic camera)."""
        return is_pitched(self.camera)

    @property
    def preference_weights(self) -> dict[str, float]:
        """The preference weights, normalised to sum 1."""
        return dict(self._weights)

    @property
    def has_ground_scale(self) -> bool:
        """True when metres can be measured on the map (gsd_m or a camera altitude)."""
        return self.gsd_m is not None or (self.camera is not None and self.camera.altitude_m is not None)

    @property
    def scale_m_per_px(self) -> float | None:
        """Metres per pixel of the spec's own ground scale: `gsd_m`, or the camera's at the image centre (None
        without one)."""
        if self.gsd_m is not None:
            return self.gsd_m
        return self.camera.gsd_m() if self.camera is not None and self.camera.altitude_m is not None else None

    def check_footprint_px(self, gsd_m: float | None) -> None:
        """Raise a SafelandError unless the landing disc (margin included) is MIN_FOOTPRINT_PX to MAX_FOOTPRINT_PX
        pixels across on a raster of `gsd_m` metres per pixel (None: a pixel footprint without a ground scale).

        `LandingSpec` checks its own scale; a caller that selects on a coarser raster (a map smaller than the
        camera's image, a coarsened ground raster) can check that one too.
        """
        if self.footprint_m is not None:
            if gsd_m is None:
                return  # nothing to measure (LandingSpec itself refuses footprint_m without a ground scale)
            across, what = (self.footprint_m + 2.0 * self.margin_m) / gsd_m, (
                f"footprint_m + 2 x margin_m = {self.footprint_m + 2.0 * self.margin_m:g} m")
        else:
            margin_px = 2.0 * self.margin_m / gsd_m if gsd_m is not None and self.margin_m > 0 else 0.0
            across = self.footprint_px + margin_px
            what = f"footprint_px = {self.footprint_px:g} px" + (" + 2 x margin_m" if margin_px else "")
        scale = f" at {gsd_m:.4g} m per pixel" if gsd_m is not None else ""
        if across < MIN_FOOTPRINT_PX:
            shown = math.floor(across * 100) / 100  # 2.999 px is shown as 2.99, not as the 3 it falls short of
            raise SafelandError(f"the landing disc, {what}, is {shown:g} px across{scale}; it must cover at least "
                                f"{MIN_FOOTPRINT_PX:g} px (the pixel below its centre and its neighbours): give a larger "
                                "footprint or a finer ground scale")
        if across > MAX_FOOTPRINT_PX:
            raise SafelandError(f"the landing disc, {what}, is {across:.0f} px across{scale}, wider than any map "
                                f"safeland reads ({MAX_FOOTPRINT_PX:g} px): give a smaller footprint or a coarser "
                                "ground scale")

    @property
    def rank_floor(self) -> int:
        """Lowest landable rank on the 0..4 scale."""
        return int(self.min_rank) if self.mode == "threshold" else MODE_MIN_RANK[self.mode]

    def radius_m(self, gsd_m: float | None) -> float | None:
        """Landing-disc radius on the ground, metres (footprint / 2 + margin); None without a ground scale.

        `gsd_m` is the map's metres per pixel, needed only for a pixel footprint.
        """
        if self.footprint_m is not None:
            return self.footprint_m / 2.0 + self.margin_m
        return (self.footprint_px / 2.0) * gsd_m + self.margin_m if gsd_m is not None else None
