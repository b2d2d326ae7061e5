"""Geometric cues from depth (thesis Ch. 4.2.1): decoding, normals, flatness, inclination, DFI.

Conventions used throughout:

- `depth_m` is *z-depth* (distance along the optical axis, OpenCV camera frame: x right, y down,
  z forward), in metres or in any consistent unit. Mid-Air's stereo disparity gives exactly this
  (`z = f * B / d`). Pixels with NaN, +-inf or depth <= 0 are *invalid*: they are masked and never
  propagate into neighbouring valid pixels' values.
- Intrinsics come as a 3x3 `K` or a horizontal field of view `hfov_deg` (square pixels, principal point
  at the image centre). With neither, `DEFAULT_HFOV_DEG` (60 degrees) is assumed; inclination is only
  mildly sensitive to it because normals are averaged over a neighbourhood.
- **Normalised depth** (DFI channel 0 and flatness input) is *normalised inverse depth* ("nearness"):
  `q = (1/z - min(1/z)) / (max(1/z) - min(1/z))` over valid pixels, 1 = nearest, 0 = farthest. It is what
  relative monocular estimators such as Depth Anything output (affine-invariant disparity), it keeps
  Mid-Air's ~65 km sky at ~0 instead of squashing the ground, and for any plane it varies linearly across
  the image, so a plane has a uniform gradient and only steps and bumps stand out. A constant map gives 0.
- **Flatness** (Eq. 4.1): `d = |grad(255 * q)| * max(H, W) / 512` (gray levels per pixel of the thesis'
  8-bit, 512 x 512 depth images, so a plane reads the same at any resolution; central differences),
  `F = 1 - exp(-G_sigma * d)` with an m x m Gaussian (m = 13 image pixels, OpenCV's sigma for that size,
  2.3 px), flatness = `1 - F = exp(-G_sigma * d)`; 1 = flat, 0 = bumpy. A tilted plane spanning the whole
  depth range of the image has `d ~ 0.5`, so flatness ~0.6 there; a depth step of a few percent of the
  range drops it to ~0 at the step.
- **Inclination** (Eq. 4.2): `I = 1 - v . n` with `n` the unit normal facing the camera and `v` the zenith
  in camera coordinates; 0 = horizontal, 1 = vertical. Normals that face *away* from the zenith
  (`v . n < 0`: overhangs or noise) would give I > 1 and are clamped to 1, i.e. "unsafe-looking".
- Invalid pixels in the outputs: normals NaN, flatness 0, inclination 1, normalised depth 0 — the
  unsafe-looking end of every cue, so a model never learns that missing depth is a good place to land.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from safeland.errors import SafelandError, missing_extra

DEFAULT_HFOV_DEG = 60.0
MIDAIR_HFOV_DEG = 90.0  # Mid-Air's cameras: 1024 px wide with f = 512 px
FLATNESS_GRAY_LEVELS = 255.0  # depth is scaled to 8-bit gray levels before its gradient, as in the thesis
FLATNESS_REFERENCE_PX = 512  # gradients are measured per pixel of a 512-px image, the thesis' input size
DEPTH_FORMATS = ("midair", "npy", "png16", "exr")

__all__ = [
    "DEFAULT_HFOV_DEG", "MIDAIR_HFOV_DEG", "DEPTH_FORMATS", "decode_midair_disparity", "read_depth", "up_from_pitch",
    "intrinsics", "valid_depth_mask", "normalized_depth", "normals_from_depth", "flatness", "inclination",
    "dfi", "DepthProvider", "FileDepth", "TransformersDepth",
]


# --------------------------------------------------------------------------------------------- decoding
def decode_midair_disparity(path_or_array: str | os.PathLike | np.ndarray) -> np.ndarray:
    """Decode a Mid-Air stereo disparity map into z-depth in metres.

    The 16-bit PNG stores float16 bit patterns; depth = 512 / disparity (Mid-Air: f = 512 px, 1 m
    baseline), so the sky (disparity 2**-7) reads as 65536 m and the ground as tens to hundreds of metres.

    Args:
        path_or_array: PNG path, or the raw uint16 (H, W) array read from it.

    Returns:
        float32 (H, W) depth in metres; NaN where the disparity is <= 0 or not finite.
    """
    if isinstance(path_or_array, np.ndarray):
        raw = path_or_array
    else:
        from safeland.io import open_image

        p = Path(path_or_array)
        if not p.is_file():
            raise SafelandError(f"{p}: no such disparity file; check the path")
        with open_image(p) as img:
            if img.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise SafelandError(
                    f"{p}: is a {img.mode} image, not a 16-bit Mid-Air disparity PNG; pass the fmt that matches it")
            raw = np.array(img)
    if raw.ndim != 2:
        raise SafelandError(f"a Mid-Air disparity map must be 2-D (H, W), got shape {raw.shape}")
    disp = np.ascontiguousarray(raw.astype(np.uint16)).view(np.float16).astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(np.isfinite(disp) & (disp > 0), 512.0 / disp, np.nan)
    return depth.astype(np.float32)


def read_depth(path: str | os.PathLike, fmt: str | None = None, scale: float = 1.0) -> np.ndarray:
    """Read a depth map file as float32 (H, W) depth (invalid -> NaN).

    Args:
        path: file to read.
        fmt: "midair" (float16-in-uint16 disparity PNG), "npy" (float array, .npy or the first array of an
            .npz), "png16" (uint16 PNG of depth * 1/scale, 0 = invalid, e.g. millimetres with scale 0.001),
            "exr" (OpenEXR, first channel). None guesses from the suffix (.npy/.npz -> npy, .exr -> exr,
            .png -> png16).
        scale: multiplies the stored values to give metres (png16, npy, exr).

    Returns:
        float32 (H, W) depth; values <= 0 or non-finite are NaN.
    """
    p = Path(path)
    if not p.is_file():
        raise SafelandError(f"{p}: no such depth file; check the path")
    if fmt is None:
        fmt = {".npy": "npy", ".npz": "npy", ".exr": "exr", ".png": "png16"}.get(p.suffix.lower())
        if fmt is None:
            raise SafelandError(f"{p}: cannot tell the depth format from the suffix; pass fmt "
                                f"({', '.join(DEPTH_FORMATS)})")
    if fmt not in DEPTH_FORMATS:
        raise SafelandError(f"fmt {fmt!r} is not a depth format; choose one of {', '.join(DEPTH_FORMATS)}")
    if not (math.isfinite(scale) and scale > 0):
        raise SafelandError(f"scale must be a positive number, got {scale}")
    if fmt == "midair":
        return decode_midair_disparity(p)
    if fmt == "npy":
        try:
            arr = np.load(p, allow_pickle=False)
            if isinstance(arr, np.lib.npyio.NpzFile):
                keys = list(arr.keys())
                if not keys:
                    raise SafelandError(f"{p}: the .npz holds no arrays")
                arr = arr["depth_m"] if "depth_m" in keys else arr[keys[0]]
            depth = np.asarray(arr, dtype=np.float64) * scale
        except SafelandError:
            raise
        except Exception as exc:  # noqa: BLE001 - a corrupt header or zip raises from many places in NumPy
            raise SafelandError(f"{p}: cannot be read as a NumPy array of numbers ({type(exc).__name__}); is the "
                                "file corrupt or truncated?") from None
    elif fmt == "png16":
        from safeland.io import open_image

        with open_image(p) as img:
            raw = np.array(img)
        if raw.ndim != 2:
            raise SafelandError(f"{p}: a png16 depth map must be single-channel, got shape {raw.shape}")
        depth = raw.astype(np.float64) * scale
    else:  # exr
        os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
        raw = cv2.imread(str(p), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise SafelandError(f"{p}: OpenCV cannot read this EXR (set OPENCV_IO_ENABLE_OPENEXR=1 before "
                                "starting Python, or convert it to .npy)")
        depth = (raw[..., 0] if raw.ndim == 3 else raw).astype(np.float64) * scale
    if depth.ndim != 2:
        raise SafelandError(f"{p}: a depth map must be 2-D (H, W), got shape {depth.shape}")
    if min(depth.shape) < 2:  # normals need a neighbour in each direction
        raise SafelandError(f"{p}: the depth map is {depth.shape[1]}x{depth.shape[0]} px; need at least 2x2")
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan)
    return depth.astype(np.float32)


# ------------------------------------------------------------------------------------------- geometry
def up_from_pitch(pitch_deg: float) -> np.ndarray:
    """Zenith in camera coordinates for a camera pitched `pitch_deg` from nadir towards its image top.

    0 -> (0, 0, -1) (nadir), 90 -> (0, -1, 0) (level, forward-looking as in Mid-Air). Same as
    `Camera.up_in_camera()`, but also accepts 90 degrees.
    """
    if not (math.isfinite(pitch_deg) and 0.0 <= pitch_deg <= 180.0):
        raise SafelandError(f"pitch_deg must be between 0 (nadir) and 180 degrees, got {pitch_deg}")
    t = math.radians(pitch_deg)
    return np.array([0.0, -math.sin(t), -math.cos(t)])


def intrinsics(shape_hw: tuple[int, int], K: np.ndarray | None = None, hfov_deg: float | None = None) -> np.ndarray:
    """3x3 float64 intrinsics from K, or from a horizontal FOV (square pixels, centred principal point).

    Default when neither is given: `DEFAULT_HFOV_DEG`.
    """
    h, w = shape_hw
    if K is not None:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise SafelandError(f"K must be a finite 3x3 intrinsic matrix with positive focal lengths, got {K!r}")
        return K
    fov = DEFAULT_HFOV_DEG if hfov_deg is None else float(hfov_deg)
    if not (0.0 < fov < 180.0):
        raise SafelandError(f"hfov_deg must be between 0 and 180 degrees, got {hfov_deg}")
    f = (w / 2.0) / math.tan(math.radians(fov) / 2.0)
    return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])


def _as_depth(depth: np.ndarray, name: str = "depth") -> np.ndarray:
    depth = np.asarray(depth)
    if depth.ndim != 2 or depth.shape[0] < 2 or depth.shape[1] < 2:
        raise SafelandError(f"{name} must be a 2-D (H, W) array of at least 2x2, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.number):
        raise SafelandError(f"{name} must be numeric, got dtype {depth.dtype}")
    return depth.astype(np.float32, copy=False)


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """bool (H, W): True where depth is finite and > 0."""
    depth = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


def normalized_depth(depth: np.ndarray) -> np.ndarray:
    """Normalised inverse depth ("nearness") float32 (H, W) in [0, 1]: 1 = nearest valid pixel.

    Min-max over valid pixels of 1/depth; invalid pixels and constant maps give 0. Invariant to the depth
    scale, so metric and relative depth give the same map.
    """
    depth = _as_depth(depth)
    valid = valid_depth_mask(depth)
    out = np.zeros(depth.shape, np.float32)
    if not valid.any():
        return out
    inv = np.zeros(depth.shape, np.float32)
    np.divide(1.0, depth, out=inv, where=valid)
    lo, hi = float(inv[valid].min()), float(inv[valid].max())
    if hi - lo <= 1e-12 * max(hi, 1e-30):
        return out
    out = (inv - lo) * np.float32(1.0 / (hi - lo))
    out[~valid] = 0.0
    return np.clip(out, 0.0, 1.0, out=out)


def normals_from_depth(depth_m: np.ndarray, K: np.ndarray | None = None, hfov_deg: float | None = None,
                       ksize: int = 7) -> np.ndarray:
    """Unit surface normals in the camera frame, facing the camera, from a z-depth map.

    The back-projected point is P(u, v) = z (x_n, y_n, 1) with x_n = (u - cx)/fx, y_n = (v - cy)/fy. Its
    image derivatives give the normal in closed form: P_v x P_u is proportional to
    (fx z_u, fy z_v, -(z + (u - cx) z_u + (v - cy) z_v)), which points towards the camera. z_u, z_v are
    3x3 Sobel derivatives; the per-pixel unit normals are averaged over a ksize x ksize box and
    renormalised (the neighbourhood averaging of Ch. 4.2.1). Normalising before averaging makes a depth
    discontinuity count as one vertical sample instead of swamping its box.

    Args:
        depth_m: (H, W) z-depth, any float dtype; invalid = NaN, inf or <= 0.
        K: 3x3 intrinsics, or None to use `hfov_deg` (default `DEFAULT_HFOV_DEG`).
        hfov_deg: horizontal field of view in degrees when K is None.
        ksize: side of the averaging box in pixels (odd, >= 1).

    Returns:
        float32 (H, W, 3) unit normals (OpenCV camera axes); NaN at invalid pixels and where no valid
        derivative lies in the box. Derivatives touching an invalid pixel are discarded, so invalid depth
        never leaks into valid normals.
    """
    depth = _as_depth(depth_m, "depth_m")
    if ksize < 1 or ksize % 2 == 0:
        raise SafelandError(f"ksize must be an odd number of pixels >= 1, got {ksize}")
    h, w = depth.shape
    Kf = intrinsics((h, w), K, hfov_deg)
    fx, fy, cx, cy = Kf[0, 0], Kf[1, 1], Kf[0, 2], Kf[1, 2]
    valid = valid_depth_mask(depth)
    z = np.array(depth, dtype=np.float32)
    z[~valid] = 0.0
    zu = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)
    zv = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)
    # A derivative is trusted only when its whole 3x3 support is valid.
    # The image border is also dropped (its one-sided derivative is halved); the box average refills it.
    good = cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                     borderValue=0) > 0
    u = (np.arange(w, dtype=np.float32) - np.float32(cx))[None, :]
    v = (np.arange(h, dtype=np.float32) - np.float32(cy))[:, None]
    # Separate (H, W) planes: much faster than strided (H, W, 3) arithmetic in numpy.
    nx = np.float32(fx) * zu
    ny = np.float32(fy) * zv
    nz = u * zu
    nz += v * zv
    nz += z
    nz *= -1.0
    # Normalise each vector before averaging so that depth discontinuities (huge z_u) count as one
    # vertical sample rather than swamping the box.
    norm = cv2.magnitude(cv2.magnitude(nx, ny), nz)
    norm[~good] = np.inf  # -> weight 0
    inv = 1.0 / norm
    nx *= inv
    ny *= inv
    nz *= inv
    if ksize > 1:
        box = dict(ddepth=-1, ksize=(ksize, ksize), normalize=False, borderType=cv2.BORDER_CONSTANT)
        nx, ny, nz = (cv2.boxFilter(c, **box) for c in (nx, ny, nz))
    norm = cv2.magnitude(cv2.magnitude(nx, ny), nz)
    norm[~(valid & (norm > 1e-6))] = np.nan  # invalid pixels, or no trusted derivative in the box
    inv = 1.0 / norm
    return cv2.merge([nx * inv, ny * inv, nz * inv])


def flatness(depth: np.ndarray, ksize: int = 13) -> np.ndarray:
    """Flatness map (Eq. 4.1): 1 = flat, 0 = bumpy.

    `d = |grad(255 * q)| * max(H, W) / 512` with q the normalised inverse depth (see module docstring),
    F = 1 - exp(-G_sigma * d) with a ksize x ksize Gaussian (sigma from OpenCV's rule for that size), returns 1 - F.
    Invalid pixels are filled with q = 0 (farthest) before the gradient, so holes look like steps
    (conservative), and are 0 in the output.

    Args:
        depth: (H, W) depth, metric or relative (only ratios matter); invalid = NaN, inf or <= 0.
        ksize: Gaussian size m in pixels (odd; thesis m = 13).

    Returns:
        float32 (H, W) in [0, 1].
    """
    depth = _as_depth(depth)
    if ksize < 1 or ksize % 2 == 0:
        raise SafelandError(f"ksize must be an odd number of pixels >= 1, got {ksize}")
    return _flatness_from_q(normalized_depth(depth), valid_depth_mask(depth), ksize)


def _flatness_from_q(q: np.ndarray, valid: np.ndarray, ksize: int) -> np.ndarray:
    # Eq. 4.1 on q in [0, 1]: gradient in 8-bit gray levels per pixel of a 512-px image.
    per_ref_px = 0.5 * FLATNESS_GRAY_LEVELS * max(q.shape) / FLATNESS_REFERENCE_PX  # central difference
    gx = cv2.Sobel(q, cv2.CV_32F, 1, 0, ksize=1, scale=per_ref_px, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(q, cv2.CV_32F, 0, 1, ksize=1, scale=per_ref_px, borderType=cv2.BORDER_REPLICATE)
    d = cv2.magnitude(gx, gy)
    if ksize > 1:
        d = cv2.GaussianBlur(d, (ksize, ksize), 0, borderType=cv2.BORDER_REPLICATE)
    flat = cv2.exp(-d)
    flat[~valid] = 0.0
    return np.clip(flat, 0.0, 1.0, out=flat)


def inclination(normals: np.ndarray, up: Sequence[float] | np.ndarray = (0.0, 0.0, -1.0)) -> np.ndarray:
    """Inclination map (Eq. 4.2): I = 1 - v . n, 0 = horizontal, 1 = vertical (or facing down).

    Args:
        normals: float (H, W, 3) unit normals in the camera frame (NaN = invalid).
        up: zenith direction in camera coordinates; (0, 0, -1) for a nadir camera, or
            `Camera.up_in_camera()` for a pitched one. Normalised here.

    Returns:
        float32 (H, W) clamped to [0, 1]; normals facing away from the zenith (v . n < 0) give 1, and NaN
        normals give 1.
    """
    normals = np.asarray(normals, dtype=np.float32)
    if normals.ndim != 3 or normals.shape[2] != 3:
        raise SafelandError(f"normals must be an (H, W, 3) array, got shape {normals.shape}")
    v = np.asarray(up, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.isfinite(v).all() or np.linalg.norm(v) == 0:
        raise SafelandError(f"up must be a non-zero 3-vector in camera coordinates, got {up!r}")
    v = (v / np.linalg.norm(v)).astype(np.float32)
    incl = np.float32(1.0) - normals @ v
    incl[~np.isfinite(incl)] = 1.0
    return np.clip(incl, 0.0, 1.0, out=incl)


def dfi(depth_m: np.ndarray, K: np.ndarray | None = None, hfov_deg: float | None = None, ksize: int = 13,
        up: Sequence[float] | np.ndarray | None = None, normals: np.ndarray | None = None) -> np.ndarray:
    """Depth, flatness, inclination stacked (the geometric input of OR-SLZNet).

    Args:
        depth_m: (H, W) z-depth, metric or relative; invalid = NaN, inf or <= 0.
        K, hfov_deg: intrinsics for the normals (see `intrinsics`).
        ksize: flatness Gaussian size and normal-averaging box size, in pixels (odd).
        up: zenith in camera coordinates; None = nadir (0, 0, -1).
        normals: optional (H, W, 3) camera-frame normals to use instead of deriving them from depth
            (e.g. a dataset's or the simulator's own).

    Returns:
        float32 (H, W, 3) in [0, 1]: normalised inverse depth (1 = near), flatness, inclination.
        Invalid pixels are (0, 0, 1).
    """
    depth = _as_depth(depth_m, "depth_m")
    if normals is None:
        normals = normals_from_depth(depth, K=K, hfov_deg=hfov_deg, ksize=ksize)
    elif np.shape(normals) != depth.shape + (3,):
        raise SafelandError(f"normals shape {np.shape(normals)} does not match depth shape {depth.shape} + (3,)")
    if ksize < 1 or ksize % 2 == 0:
        raise SafelandError(f"ksize must be an odd number of pixels >= 1, got {ksize}")
    valid = valid_depth_mask(depth)
    q = normalized_depth(depth)
    incl = inclination(normals, (0.0, 0.0, -1.0) if up is None else up)
    incl[~valid] = 1.0
    return cv2.merge([q, _flatness_from_q(q, valid, ksize), incl])


# ------------------------------------------------------------------------------------ depth providers
class DepthProvider:
    """Something that gives a depth map for an RGB image.

    Attributes:
        metric: True when `estimate` returns metres, False for relative depth (monotone in distance,
            unknown scale and shift). The cues above are scale-invariant, so both work for flatness and the
            normalised depth; metric depth also gives correct normals.
    """

    metric: bool = False

    def estimate(self, rgb: np.ndarray, *, source: str | os.PathLike | None = None) -> np.ndarray:
        """Depth for one image.

        Args:
            rgb: uint8 (H, W, 3) image.
            source: the image's file path, for providers that look depth up by file.

        Returns:
            float32 (H, W) depth at the image's resolution; NaN where unknown.
        """
        raise NotImplementedError


class FileDepth(DepthProvider):
    """Dataset depth read from files beside the images (e.g. Mid-Air `disparity/<stem>.png`).

    Args:
        depth_dir: folder holding one depth file per image, named `<image stem><suffix>`.
        fmt: depth format (see `read_depth`).
        suffix: file-name ending, e.g. ".png" or ".npy".
        scale: multiplier to metres for npy/png16/exr.
    """

    def __init__(self, depth_dir: str | os.PathLike, fmt: str = "midair", suffix: str = ".png",
                 scale: float = 1.0) -> None:
        self.depth_dir = Path(depth_dir)
        if not self.depth_dir.is_dir():
            raise SafelandError(f"{self.depth_dir}: depth folder not found; check the path")
        if fmt not in DEPTH_FORMATS:
            raise SafelandError(f"depth format {fmt!r} unknown; choose one of {', '.join(DEPTH_FORMATS)}")
        self.fmt, self.suffix, self.scale = fmt, suffix, scale
        self.metric = True

    def path_for(self, source: str | os.PathLike) -> Path:
        return self.depth_dir / (Path(source).stem + self.suffix)

    def estimate(self, rgb: np.ndarray, *, source: str | os.PathLike | None = None) -> np.ndarray:
        if source is None:
            raise SafelandError("FileDepth needs the image path (source=...) to find its depth file")
        depth = read_depth(self.path_for(source), self.fmt, self.scale)
        rgb = np.asarray(rgb)
        if rgb.shape[:2] != depth.shape:
            # Nearest keeps invalid pixels and depth edges crisp instead of inventing in-between depths.
            depth = cv2.resize(depth, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST)
        return depth


class TransformersDepth(DepthProvider):
    """Monocular depth from a Hugging Face `transformers` depth-estimation model (e.g. Depth Anything).

    Needs the extra `depth` (`pip install "safeland[depth]"`). Loads from a local folder, or from a hub id
    when this machine can reach the hub and the user has access (set `local_files_only=True` to forbid any
    download). Relative models (Depth Anything's default checkpoints) predict affine-invariant *inverse*
    depth; it is min-max normalised to q in [0, 1] and returned as relative depth 1 / (q + 0.05), so that
    `normalized_depth` of the result gives back q exactly. Metric checkpoints (e.g. "...-Metric-...") return
    metres unchanged: pass `metric=True`.

    Args:
        model: local folder or hub id.
        device: torch device string.
        metric: whether the checkpoint predicts metric depth.
        local_files_only: never contact the hub.
    """

    _SHIFT = 0.05  # keeps 1/(q + shift) finite at the farthest pixel

    def __init__(self, model: str | os.PathLike, device: str = "cpu", metric: bool = False,
                 local_files_only: bool = False) -> None:
        try:
            import torch  # noqa: F401
            from transformers import AutoImageProcessor, AutoModelForDepthEstimation
        except ImportError:
            raise missing_extra("transformers", "depth") from None
        kwargs = {"local_files_only": bool(local_files_only)}
        try:
            self.processor = AutoImageProcessor.from_pretrained(str(model), **kwargs)
            self.model = AutoModelForDepthEstimation.from_pretrained(str(model), **kwargs).to(device).eval()
        except (OSError, ValueError) as exc:
            raise SafelandError(f"depth model {model}: cannot load a transformers depth model from it "
                                f"({str(exc).splitlines()[0]}); pass a local folder saved with save_pretrained "
                                "or a hub id you can reach") from None
        self.device, self.metric = device, bool(metric)

    def estimate(self, rgb: np.ndarray, *, source: str | os.PathLike | None = None) -> np.ndarray:
        import torch

        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise SafelandError(f"depth estimation needs a uint8 (H, W, 3) RGB image, got {rgb.dtype} {rgb.shape}")
        inputs = self.processor(images=rgb, return_tensors="pt").to(self.device)
        with torch.no_grad():
            pred = self.model(**inputs).predicted_depth
        if pred.ndim == 3:
            pred = pred[:, None]
        pred = torch.nn.functional.interpolate(pred.float(), size=rgb.shape[:2], mode="bicubic",
                                               align_corners=False)[0, 0].cpu().numpy()
        if self.metric:
            return np.where(pred > 0, pred, np.nan).astype(np.float32)
        lo, hi = float(pred.min()), float(pred.max())
        q = (pred - lo) / (hi - lo) if hi > lo else np.zeros_like(pred)
        return (1.0 / (q + self._SHIFT)).astype(np.float32)
