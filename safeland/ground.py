"""Ground resolution: how many metres of ground one pixel covers, where that figure comes from, and what a model
makes of it.

A drone camera sees the same ground at 1 cm per pixel from 10 m and at 10 cm per pixel from 100 m; a person is
about 0.5 m across from above and a car 4.5 m long whatever the camera. So every perception model records the
ground resolution it was trained at (`ModelGround`, stored in its checkpoint's `extra["ground"]`), and a photo
whose ground resolution is known is resampled so that the ground appears at that working resolution.

Where a photo's ground resolution comes from (`GroundResolution.source`), in this order:
- "given": the caller's `gsd_m`, or `altitude_m` with the horizontal field of view (nadir pinhole);
- "exif": the photo's own metadata: the altitude above the take-off point (DJI's XMP `RelativeAltitude`) and
  the lens (EXIF `FocalLengthIn35mmFilm`, or `FocalLength` with the focal-plane resolution), read by Pillow
  (XMP through defusedxml). The take-off ground is assumed flat and level with the landing area;
- "geotiff": a GeoTIFF's transform (the survey path);
- "unknown": none of these. JSON outputs then say `"gsd_m": null, "gsd_source": "unknown"` and the landing
  decision treats the map cautiously (docs/ground_scale.md).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass

from safeland.errors import SafelandError
from safeland.types import MAX_GSD_M, MIN_GSD_M, check_gsd  # the one band of plausible ground resolutions

FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)  # what a 35 mm-equivalent focal length is relative to
# EXIF FocalPlaneResolutionUnit -> millimetres per unit (2 = inch, 3 = centimetre, 4 = mm, 5 = micrometre)
_PLANE_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}
_EXIF_IFD, _FOCAL_MM, _FOCAL_35MM, _PLANE_XRES, _PLANE_UNIT = 0x8769, 0x920A, 0xA405, 0xA20E, 0xA210
SOURCES = ("given", "exif", "geotiff", "unknown")


@dataclass(frozen=True)
class GroundResolution:
    """A photo's ground resolution and where it came from.

    Attributes:
        gsd_m: metres per pixel at the image centre, or None when unknown.
        source: "given", "exif", "geotiff" or "unknown".
        altitude_m: the camera's height above the ground, where known.
        pitch_deg: the camera's tilt from nadir (0 = straight down), where known.
        detail: what the figure was computed from, for reports.
    """

    gsd_m: float | None
    source: str = "unknown"
    altitude_m: float | None = None
    pitch_deg: float | None = None
    detail: str = ""

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise SafelandError(f"source must be one of {', '.join(SOURCES)}, got {self.source!r}")
        if self.gsd_m is not None:
            object.__setattr__(self, "gsd_m", check_gsd("gsd_m", self.gsd_m))
        if (self.gsd_m is None) != (self.source == "unknown"):
            raise SafelandError(f"a ground resolution of source {self.source!r} needs gsd_m "
                                f"{'None' if self.source == 'unknown' else 'set'}")

    def record(self) -> dict:
        """The JSON form every output carries: {"gsd_m", "gsd_source", ...}."""
        d = asdict(self)
        return {"gsd_m": d.pop("gsd_m"), "gsd_source": d.pop("source"), **{k: v for k, v in d.items() if v}}


UNKNOWN = GroundResolution(None)


def gsd_from_fov(altitude_m: float, width_px: int, hfov_deg: float) -> float:
    """Metres per pixel at the centre of a nadir pinhole image `width_px` wide with horizontal field of view
    `hfov_deg`, `altitude_m` above flat ground."""
    if not (isinstance(altitude_m, (int, float)) and math.isfinite(altitude_m) and altitude_m > 0):
        raise SafelandError(f"altitude_m must be a positive number of metres, got {altitude_m!r}")
    if not (isinstance(hfov_deg, (int, float)) and 0 < hfov_deg < 180):
        raise SafelandError(f"hfov_deg must be an angle in (0, 180) degrees, got {hfov_deg!r}")
    return 2.0 * altitude_m * math.tan(math.radians(hfov_deg) / 2.0) / int(width_px)


def gsd_from_lens(altitude_m: float, width_px: int, height_px: int, *, focal_35mm: float | None = None,
                  focal_mm: float | None = None, pixel_pitch_mm: float | None = None) -> float:
    """Metres per pixel at the centre of a nadir image from its lens: a 35 mm-equivalent focal length (relative to
    the 43.3 mm diagonal of a full frame, as EXIF defines it) or a focal length with the sensor's pixel pitch."""
    if focal_35mm:
        return altitude_m * FULL_FRAME_DIAGONAL_MM / (float(focal_35mm) * math.hypot(width_px, height_px))
    if focal_mm and pixel_pitch_mm:
        return altitude_m * float(pixel_pitch_mm) / float(focal_mm)
    raise SafelandError("the lens needs focal_35mm, or focal_mm with pixel_pitch_mm")


def _number(value) -> float | None:
    """An EXIF/XMP value (rational, string with a sign, ...) as a float, None where it is not a finite number."""
    try:
        x = float(value.strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return x if math.isfinite(x) else None


def _xmp_values(xmp: dict, names: tuple[str, ...]) -> dict[str, float]:
    """The numeric attributes of a parsed XMP tree (Pillow's `getxmp`) whose local names are in `names`."""
    found: dict[str, float] = {}

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if k in names and _number(v) is not None:
                    found.setdefault(k, _number(v))
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(xmp)
    return found


def read_photo_ground(path: str | os.PathLike) -> GroundResolution:
    """The ground resolution a photo's own metadata gives (source "exif"), or `UNKNOWN`.

    Needs the altitude above ground (DJI XMP `RelativeAltitude`) and the lens (EXIF `FocalLengthIn35mmFilm`,
    or `FocalLength` with `FocalPlaneXResolution`); the gimbal's pitch (XMP `GimbalPitchDegree`, -90 = nadir)
    is recorded. A photo without them, or with values that give no plausible figure, is "unknown".
    """
    from PIL import Image

    try:
        with Image.open(path) as im:
            width, height = im.size
            exif = im.getexif().get_ifd(_EXIF_IFD)
            try:
                xmp = im.getxmp()  # needs defusedxml; {} when the photo has no XMP
            except Exception:  # noqa: BLE001 - a malformed XMP packet is metadata we cannot use, not an error
                xmp = {}
    except OSError:
        return UNKNOWN
    xmp_values = _xmp_values(xmp, ("RelativeAltitude", "GimbalPitchDegree"))
    altitude = xmp_values.get("RelativeAltitude")
    if altitude is None or altitude <= 0:
        return UNKNOWN
    f35, fmm = _number(exif.get(_FOCAL_35MM)), _number(exif.get(_FOCAL_MM))
    xres, unit = _number(exif.get(_PLANE_XRES)), exif.get(_PLANE_UNIT)
    pitch_mm = _PLANE_UNIT_MM[unit] / xres if xres and unit in _PLANE_UNIT_MM else None
    try:
        gsd = gsd_from_lens(altitude, width, height, focal_35mm=f35, focal_mm=fmm, pixel_pitch_mm=pitch_mm)
    except SafelandError:
        return UNKNOWN
    gimbal = xmp_values.get("GimbalPitchDegree")
    tilt = None if gimbal is None else abs(90.0 + gimbal)  # -90 degrees is straight down
    if tilt is not None and tilt < 89.0:
        gsd /= math.cos(math.radians(tilt))  # the slant range to the centre of a tilted view
    lens = f"35 mm-equivalent {f35:g} mm" if f35 else f"{fmm:g} mm at {pitch_mm * 1000:.2f} um pixels"
    if not MIN_GSD_M <= gsd <= MAX_GSD_M:
        return UNKNOWN
    return GroundResolution(gsd, "exif", altitude_m=altitude, pitch_deg=tilt,
                            detail=f"relative altitude {altitude:g} m, {lens}")


def resolve_ground(*, gsd_m: float | None = None, altitude_m: float | None = None, hfov_deg: float | None = None,
                   width_px: int | None = None, photo: str | os.PathLike | None = None) -> GroundResolution:
    """A photo's ground resolution: the caller's `gsd_m`, else `altitude_m` with `hfov_deg` (and the photo's
    `width_px`), else the photo file's metadata, else unknown."""
    if gsd_m is not None:
        return GroundResolution(check_gsd("gsd_m", gsd_m), "given", detail="given")
    if altitude_m is not None and hfov_deg is not None:
        if width_px is None:
            raise SafelandError("width_px is needed to turn altitude_m and hfov_deg into a ground resolution")
        g = gsd_from_fov(altitude_m, width_px, hfov_deg)
        return GroundResolution(check_gsd("the ground resolution of altitude_m and hfov_deg", g), "given",
                                altitude_m=float(altitude_m), detail=f"altitude {altitude_m:g} m, hfov {hfov_deg:g} deg")
    if photo is not None:
        return read_photo_ground(photo)
    return UNKNOWN


@dataclass(frozen=True)
class ModelGround:
    """The ground resolutions a model knows, in metres per pixel of its input.

    Attributes:
        working_m: the resolution its input is resampled to when a photo's is known (the middle of its training
            band, as the network saw the training photos).
        train_m: (finest, coarsest) resolution of its training inputs.
        resolves_m: the coarsest input resolution at which it still works (chosen on validation); a coarser
            photo is upsampled for it, its map's confidence is lowered, and landing on it is refused.
    """

    working_m: float
    train_m: tuple[float, float]
    resolves_m: float

    def __post_init__(self) -> None:
        for name in ("working_m", "resolves_m"):
            check_gsd(name, getattr(self, name))
        lo, hi = (check_gsd("train_m", v) for v in self.train_m)
        if not lo <= hi:
            raise SafelandError(f"train_m must be (finest, coarsest), got {self.train_m}")
        object.__setattr__(self, "train_m", (lo, hi))

    @classmethod
    def from_record(cls, record) -> "ModelGround | None":
        """From a checkpoint's `extra["ground"]` (None where the model records none)."""
        if not isinstance(record, dict):
            return None
        try:
            return cls(float(record["working_gsd_m"]), tuple(record["train_gsd_m"]), float(record["resolves_gsd_m"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise SafelandError(f"the model's ground record {record!r} is malformed ({exc})") from None

    def record(self) -> dict:
        return {"working_gsd_m": self.working_m, "train_gsd_m": list(self.train_m), "resolves_gsd_m": self.resolves_m}

    def scale_for(self, gsd_m: float) -> float:
        """The resize factor that brings a photo of ground resolution `gsd_m` to the working resolution."""
        return check_gsd("gsd_m", gsd_m) / self.working_m

    def resize_factor(self, gsd_m: float) -> float:
        """What a photo of ground resolution `gsd_m` is resized by before the model sees it: to the working
        resolution, but never enlarged beyond the coarsest resolution the model resolves (no detail to gain)."""
        return min(self.scale_for(gsd_m), max(1.0, self.resolves_m / self.working_m))

    def resolves(self, gsd_m: float | None) -> bool:
        return gsd_m is None or gsd_m <= self.resolves_m * (1 + 1e-9)

    def too_coarse(self, gsd_m: float, what: str = "this model") -> str:
        """The refusal of a photo coarser than the model resolves, in numbers."""
        return (f"ground resolution {gsd_m:.3f} m/px is coarser than the {self.resolves_m:.3f} m/px {what} "
                "resolves: fly lower or give a finer image")
