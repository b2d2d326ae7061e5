"""Reading and writing files with clear errors and atomic writes.

Every writer goes through `atomic_path`: data is written to a temporary file in the destination folder
and renamed into place, so an interrupted run never leaves a half-written output.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np
from PIL import Image, UnidentifiedImageError

from safeland.errors import SafelandError


def _open(path: str | os.PathLike, verify: bool = False) -> Image.Image:
    """Open and decode an image (`verify`: only check that it is one; the result is then unusable)."""
    p = Path(path)
    if p.is_dir():
        raise SafelandError(f"{p}: is a folder, not an image; pass the image files (e.g. {p}/*.jpg)")
    if not p.is_file():
        raise SafelandError(f"{p}: no such file; check the path")
    try:
        img = Image.open(p)
        img.verify() if verify else img.load()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise SafelandError(f"{p}: cannot be read as an image ({exc}); is the file corrupt or truncated?") from None
    return img


IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


def numbered_images(folder: str | os.PathLike, option: str = "--images") -> list[tuple[int, Path]]:
    """The images of a video's frame folder as (frame number, path), in frame order.

    Names that hold one number each (MOTChallenge `000001.jpg`, `frame_0042.png`) give the frame numbers;
    otherwise the frames are numbered 1, 2, ... in sorted order (MOTChallenge frames are 1-based).
    """
    import re

    d = Path(folder)
    if not d.is_dir():
        raise SafelandError(f"{option} {d}: no such folder; pass the sequence's image folder (e.g. img1/)")
    files = sorted(f for f in d.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise SafelandError(f"{option} {d}: no .jpg/.png images found")
    nums = [re.fullmatch(r"\D*(\d+)", f.stem) for f in files]
    if all(nums) and len({int(m.group(1)) for m in nums}) == len(files):
        return sorted((int(m.group(1)), f) for m, f in zip(nums, files))
    return [(i + 1, f) for i, f in enumerate(files)]


def check_images(paths) -> list[tuple[int, int]]:
    """Raise one SafelandError naming the first of `paths` that is missing or not an image (header check only),
    so that a command can refuse before it writes anything; else return each image's (width, height)."""
    sizes = []
    for path in paths:
        img = _open(path, verify=True)
        sizes.append(img.size)
        img.close()
    return sizes


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read a photo as RGB uint8 (H, W, 3), whatever its mode (gray, RGBA, palette, 16-bit)."""
    img = _open(path)
    if img.mode in ("I;16", "I;16B", "I;16L", "I"):
        arr = np.asarray(img, dtype=np.float64)
        top = arr.max() if arr.max() > 0 else 1.0
        arr = np.clip(arr / top * 255.0, 0, 255).astype(np.uint8)
        return np.repeat(arr[..., None], 3, axis=2)
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


def read_label_image(path: str | os.PathLike) -> np.ndarray:
    """Read a label mask as stored: (H, W) class ids for single-channel files, (H, W, 3) for colour files.

    Palette ('P') PNGs are returned as their indices, which is how AeroScapes-style masks store class ids.
    """
    img = _open(path)
    if img.mode in ("L", "P", "I", "I;16", "I;16B", "I;16L"):
        return np.asarray(img).astype(np.int64 if img.mode.startswith("I") else np.uint8)
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


@contextlib.contextmanager
def atomic_path(dest: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `dest`; rename it onto `dest` only if the block succeeds."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=dest.suffix or ".tmp", dir=dest.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, dest)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_png(path: str | os.PathLike, array: np.ndarray, *, compress_level: int = 6,
              palette: np.ndarray | None = None) -> Path:
    """Write a uint8 (H, W) or (H, W, 3|4) array, or a uint16 (H, W) array, as PNG atomically.

    compress_level: zlib level 0..9. 6 = PIL's encoder as always; below 6, uint8 gray/RGB pictures are encoded
        by OpenCV with the SUB filter (a 1500x1000 photo: 63 ms at level 1 vs 610 ms at 6, files ~5% larger).
    palette: (N, 3) uint8 colours for a uint8 (H, W) index array: an indexed PNG that viewers show in those
        colours and that keeps the indices (one byte a pixel: ~20x faster to encode than the RGB picture).
    """
    array = np.asarray(array)
    if array.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"write_png expects uint8 or uint16, got {array.dtype}")
    if compress_level < 6 and palette is None and array.dtype == np.uint8 and (
            array.ndim == 2 or (array.ndim == 3 and array.shape[2] == 3)):
        import cv2

        bgr = array if array.ndim == 2 else np.ascontiguousarray(array[..., ::-1])
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, int(compress_level),
                                             cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB])
        if not ok:  # pragma: no cover - OpenCV refuses only impossible shapes
            raise ValueError(f"cannot encode a {array.shape} array as PNG")
        with atomic_path(path) as tmp:
            tmp.write_bytes(buf.tobytes())
        return Path(path)
    img = Image.fromarray(array)
    if palette is not None:
        img = Image.fromarray(array, mode="P") if array.ndim == 2 else img
        img.putpalette(np.asarray(palette, np.uint8).ravel().tolist())
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG", compress_level=int(compress_level))
    return Path(path)


def write_json(path: str | os.PathLike, data: object) -> Path:
    """Write JSON (indented, UTF-8) atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return Path(path)


def write_npz(path: str | os.PathLike, compress_level: int | None = None, **arrays: np.ndarray) -> Path:
    """Write a compressed .npz atomically (`compress_level` 1..9 = zlib level; None = numpy's default, 6)."""
    with atomic_path(path) as tmp:
        if compress_level is None:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)
        else:  # what savez_compressed does, with the level chosen (numpy offers no such argument)
            import zipfile

            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=int(compress_level)) as zf:
                for name, arr in arrays.items():
                    with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                        np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)
    return Path(path)


def check_out_dir(path: str | os.PathLike) -> Path:
    """Refuse an output path that exists as a file (creates nothing: call it before the work starts)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SafelandError(f"--out {p}: exists and is not a folder; choose another output path")
    return p


def ensure_out_dir(path: str | os.PathLike) -> Path:
    """Create an output folder; refuse a path that exists as a file."""
    p = check_out_dir(path)
    p.mkdir(parents=True, exist_ok=True)
    return p


def refuse_existing_files(*paths) -> None:
    """Raise one SafelandError naming the first of `paths` (None entries skipped) that exists.

    For commands that write named files (--json, --out FILE): called before any work starts.
    """
    for p in paths:
        if p is not None and Path(p).exists():
            raise SafelandError(f"{p} exists; pass --overwrite to replace it or choose another file name")


def refuse_existing(paths, out_dir: str | os.PathLike) -> None:
    """Raise one SafelandError when any of `paths` exists: commands never overwrite outputs unasked.

    Called before any work starts, so a refusal leaves nothing half-written.
    """
    existing = [Path(p) for p in paths if Path(p).exists()]
    if existing:
        raise SafelandError(f"--out {out_dir}: {len(existing)} output file(s) already exist (first: {existing[0]}); "
                            "pass --overwrite to replace them or choose another --out")


def read_yaml_mapping(path: str | os.PathLike, example: str, sections: str) -> dict:
    """Read a YAML config whose top level is a mapping.

    Args:
        path: the YAML file.
        example: a config to name in the missing-file message, e.g. "configs/default.yaml".
        sections: the top-level keys expected, named in the not-a-mapping message.
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise SafelandError(f"{p}: no such config file; pass a YAML file such as {example}")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise SafelandError(f"{p}: not valid YAML ({exc.__class__.__name__}); fix the file") from None
    if not isinstance(data, dict):
        raise SafelandError(f"{p}: a config must be a YAML mapping of sections ({sections})")
    return data


def deep_merge(base: dict, update: dict) -> dict:
    """`update` merged over a copy of `base`, section by section. Constructor/loss `kwargs` are replaced whole:
    merging two models' arguments makes no sense."""
    import copy

    out = copy.deepcopy(base)
    for k, v in (update or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict) and k != "kwargs":
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def read_yaml_config(path: str | os.PathLike, example: str, sections: str) -> dict:
    """`read_yaml_mapping`, then follow `base: other.yaml` (relative to the file that names it): each base is
    merged under the config that names it, up to 8 levels."""
    p = Path(path)
    cfg = read_yaml_mapping(p, example, sections)
    depth = 0
    while cfg.get("base"):
        base_path = (p.parent / str(cfg.pop("base"))).resolve()
        if not base_path.is_file() or depth > 8:
            raise SafelandError(f"{p}: base config {base_path} not found (or a base loop)")
        cfg = deep_merge(read_yaml_mapping(base_path, example, sections), cfg)
        p, depth = base_path, depth + 1
    return cfg


def refuse_earlier_run(out_dir: str | os.PathLike, names: tuple[str, ...], *, resume: bool, overwrite: bool) -> None:
    """Refuse to start a new run over the checkpoints of an earlier one unless asked (resume or overwrite)."""
    found = [n for n in names if (Path(out_dir) / n).exists()]
    if found and not (resume or overwrite):
        raise SafelandError(f"{out_dir} already holds a training run ({found[0]}); pass --resume to continue it, "
                            "--overwrite to start over and replace it, or choose another output folder")
