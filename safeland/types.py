"""Plain data passed between pipeline steps.

Conventions (used everywhere in the package):
- Image arrays are (H, W) or (H, W, C), row-major, pixel (x, y) = column x, row y.
- Camera frame is OpenCV's: x right, y down, z forward (optical axis).
- World frame is local ENU on flat ground: X east, Y north, Z up; the drone is at (0, 0, altitude_m).
- `pitch_deg` is the angle of the optical axis away from nadir towards the drone's forward (north)
  direction: 0 = straight down, 90 = horizon. In the nadir case the top of the image points north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from safeland.errors import SafelandError

RANK_NAMES = ("very_unsafe", "unsafe", "moderately_safe", "safe", "very_safe")
IGNORE = 255  # rank value for pixels excluded from training and metrics

# Physical ranges of a drone camera (issue 32; reasons in docs/reliability.md, "Physical ranges"). Wider than any
# drone flies, narrow enough that a typo (1e6) or an overflow (1e300) is refused instead of giving sites whose
# footprint covers no pixel.
MIN_GSD_M, MAX_GSD_M = 0.001, 5.0  # metres per pixel: a 4000 px wide 84 degree camera 2 m up .. 10 km up
MAX_ALTITUDE_M = 10_000.0  # above the service ceiling of survey drones (about 6 km); most fly under 120 m
MAX_HFOV_DEG = 170.0  # a pinhole's edge pixels are then 1/cos^2(85 deg) = 131x its centre's; at 180 its focal length is 0


def in_range(name: str, value, lo: float, hi: float, what: str = "a number", lo_open: bool = False,
             why: str = "") -> float:
    """`value` as a float in [lo, hi] ((lo, hi] with `lo_open`), else a one-sentence SafelandError naming `name`,
    the value and the bound (`why`, if given, says where the bound comes from)."""
    try:
        v = float(value)
        ok = not isinstance(value, (bool, str))
    except (TypeError, ValueError):
        v, ok = math.nan, False
    if ok and math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi:
        return v
    shown = repr(float(value)) if ok else repr(value)
    reason = f" ({why})" if why else ""
    raise SafelandError(f"{name} must be {what} in {'(' if lo_open else '['}{lo:g}, {hi:g}]{reason}, got {shown}")


def check_altitude(value, name: str = "altitude_m") -> float:
    """A camera height above the ground (metres) in (0, MAX_ALTITUDE_M], else a SafelandError naming `name`."""
    return in_range(name, value, 0.0, MAX_ALTITUDE_M, "a positive number of metres", lo_open=True,
                    why="a drone camera's height above the ground")


def check_gsd(name: str, value) -> float:
    """A ground resolution (metres per pixel) in [MIN_GSD_M, MAX_GSD_M], else a SafelandError naming `name`."""
    return in_range(name, value, MIN_GSD_M, MAX_GSD_M, "a positive number of metres per pixel",
                    why="the ground resolution of a drone camera")


@dataclass(frozen=True)
class Camera:
    """A pinhole camera above flat ground.

    Attributes:
        width_px, height_px: image size.
        fx_px, fy_px, cx_px, cy_px: intrinsics in pixels.
        altitude_m: height of the camera above the ground plane, or None when unknown.
        pitch_deg: optical axis angle from nadir (0 = nadir), see module docstring.
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    altitude_m: float | None = None
    pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px"):
            v = getattr(self, name)
            bad = isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not math.isfinite(v) or (v <= 0 and not name.startswith("c"))
            if bad:
                kind = "a finite number of pixels" if name.startswith("c") else "a positive finite number of pixels"
                raise SafelandError(f"camera {name} must be {kind}, got {v!r}")
        if self.altitude_m is not None:
            check_altitude(self.altitude_m)
        if not (0.0 <= self.pitch_deg < 90.0):
            raise SafelandError(f"pitch_deg must be in [0, 90) degrees from nadir, got {self.pitch_deg}")

    @classmethod
    def from_fov(cls, width_px: int, height_px: int, hfov_deg: float, altitude_m: float | None = None,
                 pitch_deg: float = 0.0) -> "Camera":
        """Camera with square pixels from its horizontal field of view."""
        in_range("hfov_deg", hfov_deg, 0.0, MAX_HFOV_DEG, "a horizontal field of view in degrees", lo_open=True,
                 why="towards 180 a pinhole camera's focal length and edge pixels degenerate")
        f = (width_px / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(width_px, height_px, f, f, width_px / 2.0, height_px / 2.0, altitude_m, pitch_deg)

    @classmethod
    def from_gsd(cls, width_px: int, height_px: int, gsd_m: float, altitude_m: float = 100.0) -> "Camera":
        """Nadir camera whose ground sampling distance is `gsd_m` metres per pixel at the centre."""
        gsd_m = check_gsd("gsd_m", gsd_m)
        f = check_altitude(altitude_m) / gsd_m
        return cls(width_px, height_px, f, f, width_px / 2.0, height_px / 2.0, altitude_m, 0.0)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix (float64)."""
        return np.array([[self.fx_px, 0, self.cx_px], [0, self.fy_px, self.cy_px], [0, 0, 1]], dtype=np.float64)

    def rotation_world_from_camera(self) -> np.ndarray:
        """3x3 matrix whose columns are the camera x, y, z axes in world (ENU) coordinates."""
        t = math.radians(self.pitch_deg)
        x = [1.0, 0.0, 0.0]
        y = [0.0, -math.cos(t), -math.sin(t)]
        z = [0.0, math.sin(t), -math.cos(t)]
        return np.array([x, y, z], dtype=np.float64).T

    def up_in_camera(self) -> np.ndarray:
        """World up (zenith) direction in camera coordinates: (0, 0, -1) for a nadir camera."""
        return self.rotation_world_from_camera().T @ np.array([0.0, 0.0, 1.0])

    def gsd_m(self) -> float:
        """Metres per pixel at the image centre (nadir approximation; needs altitude)."""
        if self.altitude_m is None:
            raise SafelandError("the camera altitude is unknown: give the camera its altitude_m (or gsd_m)")
        slant = self.altitude_m / math.cos(math.radians(self.pitch_deg))
        return slant / self.fx_px


@dataclass
class SafetyMap:
    """A dense safety map for one image.

    Attributes:
        score: float32 (H, W) in [0, 1], 1 = safest.
        ranks: uint8 (H, W) in 0..levels-1 (0 = very unsafe), 255 = unknown; None for score-only maps.
        confidence: float32 (H, W) in [0, 1], how sure the model is of `ranks`; None when unknown.
        levels: number of ordinal ranks (5 for OR-SLZNet, 3 for the continuous grades).
    """

    score: np.ndarray
    ranks: np.ndarray | None = None
    confidence: np.ndarray | None = None
    levels: int = 5

    def __post_init__(self) -> None:
        self.score = np.asarray(self.score, dtype=np.float32)
        if self.score.ndim != 2:
            raise SafelandError(f"a safety map score must be a 2-D (H, W) array, got shape {self.score.shape}")
        if not np.isfinite(self.score).all():
            raise SafelandError("the safety map score contains NaN or infinite values")
        for name in ("ranks", "confidence"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != self.score.shape:
                raise SafelandError(f"safety map {name} shape {arr.shape} differs from score shape {self.score.shape}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.score.shape  # type: ignore[return-value]

    @classmethod
    def from_ranks(cls, ranks: np.ndarray, levels: int = 5, confidence: np.ndarray | None = None) -> "SafetyMap":
        """Map whose score is rank / (levels - 1); unknown (255) pixels score 0 (treated as unsafe)."""
        ranks = np.asarray(ranks, dtype=np.uint8)
        score = np.where(ranks == IGNORE, 0.0, ranks.astype(np.float32) / (levels - 1)).astype(np.float32)
        return cls(score=score, ranks=ranks, confidence=confidence, levels=levels)


@dataclass
class LandingSite:
    """One candidate landing site, ranked by `landing.select_sites`.

    Pixel coordinates are in the safety map's image; metric coordinates are on the ground plane
    relative to the point directly below the drone (east, north), when the camera is known.
    """

    center_px: tuple[float, float]
    radius_px: float
    score: float
    min_rank: int
    mean_rank: float
    confidence: float | None  # mean model confidence in the footprint; None when the map has none
    center_m: tuple[float, float] | None = None
    radius_m: float | None = None
    clearance_m: float | None = None
    clearance_px: float | None = None
    ellipse_px: tuple[float, float, float] | None = None  # (semi-axis x, semi-axis y, angle_deg) in the image
    reasons: list[str] = field(default_factory=list)
    ellipse_center_px: tuple[float, float] | None = None  # centre of `ellipse_px` (not the image of the disc centre)

    def to_dict(self) -> dict:
        """JSON-ready dict (floats rounded for readability)."""
        def r(v):
            if v is None:
                return None
            if isinstance(v, (tuple, list)):
                return [r(x) for x in v]
            return round(float(v), 4)
        return {
            "center_px": r(self.center_px), "radius_px": r(self.radius_px), "center_m": r(self.center_m),
            "radius_m": r(self.radius_m), "score": r(self.score), "min_rank": int(self.min_rank),
            "mean_rank": r(self.mean_rank), "confidence": r(self.confidence), "clearance_m": r(self.clearance_m),
            "clearance_px": r(self.clearance_px), "ellipse_px": r(self.ellipse_px), "reasons": list(self.reasons),
            "ellipse_center_px": r(self.ellipse_center_px),
        }
