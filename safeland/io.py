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

# Files shipped inside the package: the models with their cards, and the JSON schemas of the outputs.
PACKAGE_DIR = Path(__file__).resolve().parent
WEIGHTS_DIR = PACKAGE_DIR / "weights"
SCHEMAS_DIR = PACKAGE_DIR / "schemas"

# The largest image read: 256 megapixels (16000 x 16000), far above the 48 MP of the largest drone cameras;
# `safeland map` maps photos above 36 MP in windows. A larger orthophoto must be cut into tiles first. Pillow's own
# decompression-bomb limit (an exception above 179 MP) is raised to this one, which `open_image` checks itself from
# the header before anything is decoded: otherwise an image between the two would be refused as over the limit.
MAX_IMAGE_PIXELS = 256_000_000
Image.MAX_IMAGE_PIXELS = max(Image.MAX_IMAGE_PIXELS or 0, MAX_IMAGE_PIXELS)  # Pillow errors at twice this


def open_image(path: str | os.PathLike, verify: bool = False) -> Image.Image:
    """Open and decode an image (`verify`: only check that it is one; the result is then unusable).

    Raises:
        SafelandError: missing, a folder, not an image, corrupt or truncated, or larger than MAX_IMAGE_PIXELS.
    """
    import warnings

    p = Path(path)
    if p.is_dir():
        raise SafelandError(f"{p}: is a folder, not an image; pass the image files (e.g. {p}/*.jpg)")
    if not p.is_file():
        raise SafelandError(f"{p}: no such file; check the path")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # refused below, with the reason
            img = Image.open(p)
        pixels = img.width * img.height
        if pixels > MAX_IMAGE_PIXELS:
            img.close()
            raise _too_large(p, f"{img.width}x{img.height} px")
        img.verify() if verify else img.load()
    except Image.DecompressionBombError:
        raise _too_large(p, f"over {2 * Image.MAX_IMAGE_PIXELS // 1_000_000} megapixels") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError, EOFError) as exc:
        raise SafelandError(f"{p}: cannot be read as an image ({exc}); is the file corrupt or truncated?") from None
    return img


def _too_large(p: Path, size: str) -> SafelandError:
    return SafelandError(f"{p}: the image ({size}) is larger than the {MAX_IMAGE_PIXELS // 1_000_000} megapixels "
                         "safeland reads at once; cut it into tiles (e.g. gdal_retile.py or vips dzsave) and pass "
                         "the tiles")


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


MIN_IMAGE_PX = 8  # the smallest side a safety model runs on (one 8-px output cell)


def check_images(paths, decode: bool = False, min_px: int = 1) -> list[tuple[int, int]]:
    """Raise one SafelandError naming the first of `paths` that is missing or not an image, so that a command
    can refuse before it writes anything; else return each image's (width, height).

    Args:
        decode: decode each image in full (finds a truncated JPEG body); else read the headers only.
        min_px: the smallest width and height accepted.
    """
    sizes = []
    for path in paths:
        img = open_image(path, verify=not decode)
        sizes.append(img.size)
        img.close()
        if min(img.size) < min_px:
            raise SafelandError(f"{path}: the image is too small ({img.width}x{img.height} px); need at least "
                                f"{min_px}x{min_px}")
    return sizes


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read a photo as RGB uint8 (H, W, 3), whatever its mode (gray, RGBA, palette, 16-bit)."""
    img = open_image(path)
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
    img = open_image(path)
    if img.mode in ("L", "P", "I", "I;16", "I;16B", "I;16L"):
        return np.asarray(img).astype(np.int64 if img.mode.startswith("I") else np.uint8)
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


def read_torch_file(path: str | os.PathLike, fix: str) -> object:
    """`torch.load` a checkpoint safely: tensors, dicts, lists, strings and numbers only (`weights_only=True`).

    A pickle can run any code while it is read, so a checkpoint from someone else must never be unpickled
    in full; every checkpoint safeland reads goes through here. `fix` ends the error sentence (what to do).
    A file that is no PyTorch checkpoint at all (a text file, an empty file, another zip archive) is said to
    be so, apart from the refusal of a real checkpoint that holds other objects.
    """
    import pickle

    import torch

    p = Path(path)
    _refuse_non_checkpoint(p, fix)
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        text = str(exc).lower()
        if "weights only" in text and "unsupported operand" not in text:  # torch's refusal of an object
            raise SafelandError(f"{p}: holds objects other than tensors, numbers and strings, which safeland "
                                f"refuses to unpickle (they could run code); {fix}") from None
        raise SafelandError(f"{p}: cannot be read as a torch checkpoint (its pickle is corrupt); is it "
                            f"truncated? {fix}") from None
    except Exception as exc:  # noqa: BLE001 - torch raises many types for corrupt files
        raise SafelandError(f"{p}: cannot be read as a torch checkpoint ({type(exc).__name__}); is it corrupt "
                            f"or truncated? {fix}") from None


def _refuse_non_checkpoint(p: Path, fix: str) -> None:
    """Refuse a file that is neither a PyTorch zip archive (`torch.save`) nor a pickle (its legacy format)."""
    import zipfile

    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise SafelandError(f"{p}: cannot be read ({exc.strerror or exc}); {fix}") from None
    if head[:4] == b"PK\x03\x04":
        try:
            with zipfile.ZipFile(p) as zf:
                names = zf.namelist()
        except (zipfile.BadZipFile, OSError, ValueError):
            raise SafelandError(f"{p}: not a PyTorch checkpoint that can be read (a damaged or truncated zip "
                                f"archive); {fix}") from None
        if not any(n == "data.pkl" or n.endswith("/data.pkl") for n in names):
            raise SafelandError(f"{p}: a zip archive, but not a PyTorch checkpoint (no data.pkl in it); {fix}")
        return
    if len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5:  # a pickle: torch.save's legacy format
        return
    if not head:
        what = "an empty file"
    else:
        try:
            head.decode("utf-8")
            what = "a text file"
        except UnicodeDecodeError as exc:
            what = "a text file" if exc.start >= len(head) - 4 else "neither a zip archive nor a pickle"
    raise SafelandError(f"{p}: not a PyTorch checkpoint at all ({what}); {fix}")


# Temporary files are named `.safeland-tmp-<pid>-<name>...` beside their destination: recognisable, and
# removable by the next run once the process that made them is gone (`clean_stale_temp_files`).
TEMP_PREFIX = ".safeland-tmp-"


def _umask() -> int:
    """The process umask (os.umask is the portable way to read it: set, then restore at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_paths(dests) -> Iterator[list[Path]]:
    """Yield one temporary path beside each of `dests`; only if the block succeeds are they renamed onto
    `dests`, all together at the end (so a set of outputs appears whole: a kill can split it only during the
    renames themselves). The files get the permissions any new file gets (0666 less the umask; `mkstemp`
    alone would leave them 0600).

    A failure to write (no space, no permission, a file where a folder should be) is one SafelandError naming
    the destination, and the temporary files are removed.
    """
    dests = [Path(d) for d in dests]
    tmps: list[Path] = []
    mode = 0o666 & ~_umask()
    try:
        for dest in dests:
            check_out_file(dest)
            try:
                dest.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-{dest.name}.",
                                           suffix=dest.suffix or ".tmp", dir=dest.parent)
            except OSError as exc:
                raise SafelandError(f"{dest}: cannot be written ({exc.strerror or exc}); choose another path") \
                    from None
            os.close(fd)
            tmps.append(Path(tmp))
            os.chmod(tmp, mode)
        current = dests[0] if dests else None
        try:
            yield tmps
            for tmp, dest in zip(tmps, dests):
                current = dest
                os.replace(tmp, dest)
        except OSError as exc:
            raise SafelandError(f"{current}: writing it failed ({exc.strerror or exc}); check the free space and "
                                "permissions") from None
    finally:
        for tmp in tmps:
            if tmp.exists():
                tmp.unlink()


@contextlib.contextmanager
def atomic_path(dest: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `dest`; rename it onto `dest` only if the block succeeds
    (`atomic_paths` for one file)."""
    with atomic_paths([dest]) as (tmp,):
        yield tmp


def process_alive(pid: int) -> bool:
    """Whether process `pid` runs (a temporary file whose writer is dead may be removed)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def clean_stale_temp_files(folder: str | os.PathLike) -> int:
    """Remove the temporary files that killed runs left in `folder` (those of live processes are kept);
    returns how many were removed."""
    import re

    removed = 0
    d = Path(folder)
    if not d.is_dir():
        return 0
    for f in d.glob(f"{TEMP_PREFIX}*"):
        m = re.match(re.escape(TEMP_PREFIX) + r"(\d+)-", f.name)
        if f.is_file() and m and not process_alive(int(m.group(1))):
            with contextlib.suppress(OSError):
                f.unlink()
                removed += 1
    return removed


def save_png(path: str | os.PathLike, array: np.ndarray, *, compress_level: int = 6,
             palette: np.ndarray | None = None) -> None:
    """Write a uint8 (H, W) or (H, W, 3|4) array, or a uint16 (H, W) array, as PNG in place (for a path from
    `atomic_paths`; else use `write_png`).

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

        _save_with_opencv(path, array, ".png", [cv2.IMWRITE_PNG_COMPRESSION, int(compress_level),
                                                cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB])
        return
    img = Image.fromarray(array)
    if palette is not None:
        img = Image.fromarray(array, mode="P") if array.ndim == 2 else img
        img.putpalette(np.asarray(palette, np.uint8).ravel().tolist())
    img.save(path, format="PNG", compress_level=int(compress_level))


# Pictures (overlays, sites pictures, heat maps) are for looking at; the exact ranks and scores are in the ranks
# PNG and the .npz. JPEG at quality 90 encodes them much faster than a PNG at zlib level 1 (the writers' time per
# photo in docs/throughput.md); "png" keeps them lossless.
PICTURE_FORMATS = ("jpg", "png")
JPEG_QUALITY = 90


def check_picture_format(fmt) -> str:
    """A picture format among `PICTURE_FORMATS`."""
    if fmt not in PICTURE_FORMATS:
        raise SafelandError(f"the picture format must be one of {', '.join(PICTURE_FORMATS)}, got {fmt!r}")
    return fmt


def save_picture(path: str | os.PathLike, array: np.ndarray, fmt: str = "jpg", *, compress_level: int = 6) -> None:
    """Write a uint8 gray (H, W) or RGB (H, W, 3) picture in place as JPEG (quality `JPEG_QUALITY`) or PNG (for a
    path from `atomic_paths`; else use `write_picture`)."""
    if check_picture_format(fmt) == "png":
        save_png(path, array, compress_level=compress_level)
        return
    import cv2

    array = np.asarray(array)
    if array.dtype != np.uint8 or not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] == 3)):
        raise ValueError(f"a JPEG picture must be uint8 gray or RGB, got {array.dtype} {array.shape}")
    _save_with_opencv(path, array, ".jpg", [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])


def _save_with_opencv(path, array: np.ndarray, ext: str, params: list[int]) -> None:
    """Encode a uint8 gray or RGB array with OpenCV (which wants BGR) and write the bytes to `path`."""
    import cv2

    bgr = array if array.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(array), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(ext, bgr, params)
    if not ok:  # pragma: no cover - OpenCV refuses only impossible shapes
        raise ValueError(f"cannot encode a {array.shape} array as {ext}")
    Path(path).write_bytes(buf.tobytes())


def write_picture(path: str | os.PathLike, array: np.ndarray, fmt: str = "jpg", *, compress_level: int = 6) -> Path:
    """`save_picture` atomically."""
    with atomic_path(path) as tmp:
        save_picture(tmp, array, fmt, compress_level=compress_level)
    return Path(path)


def save_npz(path: str | os.PathLike, compress_level: int | None = None, **arrays: np.ndarray) -> None:
    """Write a compressed .npz in place (`compress_level` 1..9 = zlib level; None = numpy's default, 6; for a
    path from `atomic_paths`, else use `write_npz`)."""
    if compress_level is None:
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return
    import zipfile  # what savez_compressed does, with the level chosen (numpy offers no such argument)

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=int(compress_level)) as zf:
        for name, arr in arrays.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asanyarray(arr), allow_pickle=False)


def write_png(path: str | os.PathLike, array: np.ndarray, *, compress_level: int = 6,
              palette: np.ndarray | None = None) -> Path:
    """`save_png` atomically."""
    with atomic_path(path) as tmp:
        save_png(tmp, array, compress_level=compress_level, palette=palette)
    return Path(path)


def write_json(path: str | os.PathLike, data: object) -> Path:
    """Write JSON (indented, UTF-8) atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return Path(path)


def write_npz(path: str | os.PathLike, compress_level: int | None = None, **arrays: np.ndarray) -> Path:
    """`save_npz` atomically."""
    with atomic_path(path) as tmp:
        save_npz(tmp, compress_level=compress_level, **arrays)
    return Path(path)


def _check_creatable(p: Path, what: str) -> None:
    """Refuse a path that cannot be created: one of its parents is a file, or the nearest existing one is not
    writable."""
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise SafelandError(f"{what} {p}: {parent} is a file, not a folder; choose another output path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SafelandError(f"{what} {p}: no permission to write in {parent}; choose another output path")


def check_out_file(path: str | os.PathLike) -> Path:
    """Refuse an output file path that is a folder or cannot be created (creates nothing)."""
    p = Path(path)
    if p.is_dir():
        raise SafelandError(f"{p}: is a folder; give a file name to write")
    _check_creatable(p, "output")
    return p


def check_out_dir(path: str | os.PathLike) -> Path:
    """Refuse an output folder that exists as a file or cannot be created (creates nothing: call it before
    the work starts)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise SafelandError(f"--out {p}: exists and is not a folder; choose another output path")
    _check_creatable(p, "--out")
    return p


def ensure_out_dir(path: str | os.PathLike) -> Path:
    """Create an output folder; refuse a path that exists as a file or cannot be created."""
    p = check_out_dir(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SafelandError(f"--out {p}: cannot create this folder ({exc.strerror or exc}); choose another "
                            "output path") from None
    clean_stale_temp_files(p)
    return p


def refuse_existing_files(*paths, overwrite: bool = False) -> None:
    """Raise one SafelandError naming the first of `paths` (None entries skipped) that exists (unless
    `overwrite`) or cannot be created (`check_out_file`).

    For commands that write named files (--json, --out FILE): called before any work starts. Removes the
    temporary files a killed run left beside them (`clean_stale_temp_files`).
    """
    for p in paths:
        if p is not None:
            clean_stale_temp_files(Path(p).parent)
        if p is not None:
            check_out_file(p)
        if p is not None and not overwrite and Path(p).exists():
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
    except UnicodeDecodeError:
        raise SafelandError(f"{p}: a config must be UTF-8 text; is this the right file?") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: {getattr(exc, 'problem', '')}" if mark is not None else exc.__class__.__name__
        raise SafelandError(f"{p}: not valid YAML ({where}); fix the file") from None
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
