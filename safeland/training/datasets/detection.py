"""Detection ground truth: COCO JSON, YOLO txt folders, VisDrone txt and AeroScapes masks, as one sample type.

Every reader returns `DetectionSample`s with boxes as float32 (N, 4) `xyxy` pixel edges and `class_ids` into
`safeland.dynamic.detect.CLASSES` (source names mapped by `classes.SOURCE_CLASSES`; unmapped classes are dropped and
counted in the reader's `dropped` result). Splits of the shared sets go by group (sequence, video place, id block),
never by frame: `shared_detection_samples(name, root, split)`.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import json
import os
import re
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safeland.labels.agents import CLASSES, class_id
from safeland.errors import SafelandError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


@dataclass
class DetectionSample:
    """One image's boxes. `group`: the split unit it belongs to (sequence, place, id block); `clipped`: boxes
    that reached past the image and were clipped to it (`read_coco`, `fit_to_image`)."""

    image_path: Path
    boxes: np.ndarray  # float32 (N, 4) x1, y1, x2, y2 in pixels
    class_ids: np.ndarray  # int64 (N,) indices into CLASSES
    group: str = ""
    width: int | None = None
    height: int | None = None
    dropped: Counter = field(default_factory=Counter)  # source class name -> boxes not mapped onto CLASSES
    clipped: int = 0

    @property
    def id(self) -> str:
        return self.image_path.stem


def _empty() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((0, 4), np.float32), np.zeros((0,), np.int64)


def read_coco(json_path: str | os.PathLike, images_dir: str | os.PathLike | None = None) -> list[DetectionSample]:
    """Samples of a COCO detection file (`images`, `annotations` with `bbox` [x, y, w, h], `categories`).

    Args:
        json_path: the instances file.
        images_dir: folder of the images; default `images/` beside the file when it exists, else its folder.

    Crowd boxes are dropped. Images without a box are kept (negatives). The file is validated as it loads
    (`coco_samples`): a malformed entry is one SafelandError naming the file (as given) and the entry; boxes
    that reach past their image (where the file gives its width and height) are clipped to it and counted in
    each sample's `clipped`.
    """
    shown = os.fspath(json_path)
    path = Path(json_path)
    data = _load_json(path, shown)
    if images_dir is None:
        images_dir = path.parent / "images" if (path.parent / "images").is_dir() else path.parent
    with _gc_paused():
        return coco_samples(data, shown, images_dir)


def fit_to_image(sample: DetectionSample, width: int, height: int) -> DetectionSample:
    """Clip a sample's boxes to a `width` x `height` image, once its size is known (a COCO file without
    sizes); counts the clipped boxes in `sample.clipped` and sets its size. A box wholly outside is refused."""
    n = len(sample.boxes)
    boxes, clipped, outside = _clip_boxes(sample.boxes.astype(np.float64), np.full(n, float(width)),
                                          np.full(n, float(height)))
    outside = np.flatnonzero(outside)
    if len(outside):
        b = sample.boxes[outside[0]]
        raise SafelandError(f"{sample.image_path}: a ground-truth box [{b[0]:g}, {b[1]:g}, {b[2]:g}, {b[3]:g}] "
                            f"(x1, y1, x2, y2) lies wholly outside the {width}x{height} px image; fix the box")
    sample.boxes, sample.width, sample.height = boxes.astype(np.float32), int(width), int(height)
    sample.clipped += int(clipped.sum())
    return sample


# ------------------------------------------------------------------------- COCO files, validated on load
# A box corner farther than this from the image's origin is no box in pixels (and is infinite as float32).
MAX_BOX_PX = 1e7
_ABSENT = object()  # the value of a key an entry does not have
_NUMBER = (int, float)  # JSON numbers; bool (true, false) is not one


@contextlib.contextmanager
def _gc_paused():
    """The cyclic garbage collector paused: building a million small dicts and lists (none in a cycle) would
    otherwise trigger it again and again (json.load of 10^6 boxes: 7.4 s with it, 4.1 s without)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _load_json(path: Path, shown: str):
    """The parsed JSON of a COCO file; every way it can fail to parse is one SafelandError naming `shown`."""
    try:
        with open(path, encoding="utf-8") as fh, _gc_paused():
            return json.load(fh)
    except OSError as exc:
        raise SafelandError(f"{shown}: cannot read the file ({exc.strerror or exc}); check the path") from None
    except UnicodeDecodeError:
        raise SafelandError(f"{shown}: not UTF-8 text, so not a COCO JSON file; give a COCO instances file") from None
    except RecursionError:
        raise SafelandError(f"{shown}: its JSON is nested too deeply to be a COCO file; give a COCO instances "
                            "file") from None
    except json.JSONDecodeError as exc:
        raise SafelandError(f"{shown}: not valid JSON ({exc}); give a COCO instances file") from None
    except ValueError:  # an integer of more than 4300 digits (Python's limit on reading one)
        raise SafelandError(f"{shown}: holds a number too long to read, so it is no COCO file; give a COCO "
                            "instances file") from None


def _show(value) -> str:
    """A JSON value as it would be written, shortened."""
    if value is _ABSENT:
        return "nothing"
    try:
        text = json.dumps(value, allow_nan=True)
    except (TypeError, ValueError, RecursionError):
        text = type(value).__name__
    return text if len(text) <= 60 else text[:57] + "..."


def _label(what: str, i: int, entry) -> str:
    """`annotations[3] (id 7)`: an entry by its place in the file, and its id where it has a usable one."""
    eid = entry.get("id") if type(entry) is dict else None
    return f"{what}[{i}]" + (f" (id {_show(eid)})" if type(eid) in (int, str) else "")


def _objects(entries: list, what: str, shown: str) -> None:
    if not entries or set(map(type, entries)) == {dict}:
        return
    bad = next((i for i, e in enumerate(entries) if type(e) is not dict), None)
    if bad is not None:
        raise SafelandError(f"{shown}: {what}[{bad}] is {_show(entries[bad])}, not an object; every entry of "
                            f"'{what}' must be a JSON object")


def _column(entries: list, key: str, what: str, shown: str, places: list | None = None) -> list:
    """Each entry's `key`, which must be an integer or a string (an id)."""
    values = [e.get(key, _ABSENT) for e in entries]
    if not set(map(type, values)) <= {int, str}:
        i = next(i for i, v in enumerate(values) if type(v) not in (int, str))
        at = places[i] if places is not None else i
        got = f"no {key}" if values[i] is _ABSENT else f"{key} {_show(values[i])}"
        raise SafelandError(f"{shown}: {_label(what, at, entries[i])} has {got}; it must be an integer or a string")
    return values


def _first_repeat(values: list) -> int | None:
    seen: set = set()
    for i, v in enumerate(values):
        if v in seen:
            return i
        seen.add(v)
    return None


def _finite_number(v) -> bool:
    try:
        return type(v) in _NUMBER and np.isfinite(float(v))
    except OverflowError:  # an integer beyond float
        return False


def _coco_images(images: list, shown: str):
    """Ids, file names, widths and heights (NaN where the file gives none) of a COCO file's images."""
    _objects(images, "images", shown)
    ids = _column(images, "id", "images", shown)
    rep = _first_repeat(ids)
    if rep is not None:
        raise SafelandError(f"{shown}: images[{rep}] repeats id {_show(ids[rep])}; each image needs its own id")
    files = [im.get("file_name", _ABSENT) for im in images]
    bad = next((i for i, f in enumerate(files) if type(f) is not str or not f.strip() or "\x00" in f), None)
    if bad is not None:
        got = "no file_name" if files[bad] is _ABSENT else f"file_name {_show(files[bad])}"
        raise SafelandError(f"{shown}: {_label('images', bad, images[bad])} has {got}; every image needs its file "
                            "name, a non-empty string")
    sizes = []
    for key in ("width", "height"):
        values = [im.get(key) for im in images]  # absent or null: unknown (read from the image where needed)
        bad = next((i for i, v in enumerate(values) if v is not None and not (_finite_number(v) and v >= 1)), None)
        if bad is not None:
            raise SafelandError(f"{shown}: {_label('images', bad, images[bad])} has {key} {_show(values[bad])}; "
                                "it must be a positive number of pixels, or left out")
        sizes.append(np.array([np.nan if v is None else float(v) for v in values], np.float64))
    return ids, files, sizes[0], sizes[1]


def _coco_categories(cats: list, shown: str) -> dict:
    """Category id -> name."""
    _objects(cats, "categories", shown)
    ids = _column(cats, "id", "categories", shown)
    rep = _first_repeat(ids)
    if rep is not None:
        raise SafelandError(f"{shown}: categories[{rep}] repeats id {_show(ids[rep])}; each category needs its own id")
    names = [c.get("name", "") for c in cats]
    bad = next((i for i, n in enumerate(names) if type(n) is not str), None)
    if bad is not None:
        raise SafelandError(f"{shown}: {_label('categories', bad, cats[bad])} has name {_show(names[bad])}; a "
                            "category's name must be a string")
    return dict(zip(ids, names))


def _coco_boxes(raw: list, shown: str, anns: list, places: list) -> np.ndarray:
    """float64 (N, 4) [x, y, w, h] of the `bbox` values `raw`, each 4 finite numbers (vectorised: one pass of
    type checks over the values, then numpy; the slow search runs only to name a bad one)."""
    arr = None
    if not raw:
        return np.zeros((0, 4))
    if set(map(type, raw)) == {list} and set(map(len, raw)) == {4} and \
            set(map(type, itertools.chain.from_iterable(raw))) <= set(_NUMBER):
        try:
            arr = np.array(raw, np.float64)
        except OverflowError:  # an integer beyond float: found below
            arr = None
    bad = None
    if arr is None:
        bad = next(i for i, b in enumerate(raw) if not (type(b) is list and len(b) == 4 and
                                                         all(_finite_number(v) for v in b)))
    else:
        rows = np.flatnonzero(~np.isfinite(arr).all(axis=1))
        bad = int(rows[0]) if len(rows) else None
    if bad is not None:
        got = "no bbox" if raw[bad] is _ABSENT else f"bbox {_show(raw[bad])}"
        raise SafelandError(f"{shown}: {_label('annotations', places[bad], anns[bad])} has {got}; it must be "
                            "[x, y, width, height], 4 finite numbers")
    return arr


def _clip_boxes(xyxy: np.ndarray, width: np.ndarray, height: np.ndarray):
    """Boxes clipped to their images where the size is known (finite): (boxes, bool clipped, bool outside)."""
    known = np.isfinite(width) & np.isfinite(height)
    x1, y1, x2, y2 = xyxy.T
    outside = known & ((x2 <= 0) | (y2 <= 0) | (x1 >= width) | (y1 >= height))
    past = known & ((x1 < 0) | (y1 < 0) | (x2 > width) | (y2 > height))
    hi = np.stack([width, height, width, height], axis=1)
    inside = np.minimum(np.maximum(xyxy, 0.0), np.where(known[:, None], hi, np.inf))
    return np.where(known[:, None], inside, xyxy), past & ~outside, outside


def coco_samples(data, shown: str, images_dir: str | os.PathLike) -> list[DetectionSample]:
    """Validate a parsed COCO document and turn it into samples (`read_coco`; `shown` names the file).

    Checked: the types of every field used (ids integers or strings, file names non-empty strings, sizes
    positive numbers, `bbox` 4 finite numbers, `iscrowd` 0/1), unique image and category ids, annotations
    naming a listed image; for the boxes of the detector's classes a positive area, corners within
    `MAX_BOX_PX`, and some part inside their image where its size is given (the rest is clipped and counted).
    """
    if not isinstance(data, dict) or not isinstance(data.get("images"), list):
        raise SafelandError(f"{shown}: not a COCO detection file (needs lists 'images' and 'annotations'); give a "
                            "COCO instances file")
    anns, cats = data.get("annotations", []), data.get("categories", [])
    for key, value in (("annotations", anns), ("categories", cats)):
        if not isinstance(value, list):
            raise SafelandError(f"{shown}: '{key}' must be a list, got {_show(value)}; give a COCO instances file")
    ids, files, widths, heights = _coco_images(data["images"], shown)
    names = _coco_categories(cats, shown)
    _objects(anns, "annotations", shown)
    crowd = [a.get("iscrowd", 0) for a in anns]
    if not set(map(type, crowd)) <= {int, bool, type(None)}:
        i = next(i for i, c in enumerate(crowd) if type(c) not in (int, bool, type(None)))
        raise SafelandError(f"{shown}: {_label('annotations', i, anns[i])} has iscrowd {_show(crowd[i])}; it must "
                            "be 0 or 1")
    places = [i for i, c in enumerate(crowd) if not c] if any(crowd) else range(len(anns))  # crowds dropped
    kept = [anns[i] for i in places] if len(places) < len(anns) else anns
    index = {v: k for k, v in enumerate(ids)}
    image_ids = _column(kept, "image_id", "annotations", shown, places)
    img = np.fromiter(map(index.get, image_ids, itertools.repeat(-1)), np.int64, len(kept))
    if (img < 0).any():
        k = int(np.argmax(img < 0))
        raise SafelandError(f"{shown}: {_label('annotations', places[k], kept[k])} names image_id "
                            f"{_show(image_ids[k])}, which is not listed in 'images'; fix it or list the image")
    cat_ids = _column(kept, "category_id", "annotations", shown, places)
    source = {c: names.get(c, str(c)) for c in set(cat_ids)}
    lut = {c: -1 if class_id(name) is None else class_id(name) for c, name in source.items()}
    cls = np.fromiter(map(lut.__getitem__, cat_ids), np.int64, len(kept))
    xywh = _coco_boxes([a.get("bbox", _ABSENT) for a in kept], shown, kept, places)
    mapped = np.flatnonzero(cls >= 0)
    with np.errstate(over="ignore", invalid="ignore"):
        xyxy = np.concatenate([xywh[mapped, :2], xywh[mapped, :2] + xywh[mapped, 2:]], axis=1)
    for bad, why in ((~((xywh[mapped, 2] > 0) & (xywh[mapped, 3] > 0)), "a box of no area; width and height "
                      "must be positive"),
                     (~(np.abs(xyxy) <= MAX_BOX_PX).all(axis=1), f"a box corner beyond {MAX_BOX_PX:g} px; it is no "
                      "box in pixels")):
        if bad.any():
            k = int(mapped[np.argmax(bad)])
            raise SafelandError(f"{shown}: {_label('annotations', places[k], kept[k])} has bbox "
                                f"{_show(kept[k]['bbox'])}, {why}")
    xyxy, past, outside = _clip_boxes(xyxy, widths[img[mapped]], heights[img[mapped]])
    if outside.any():
        k = int(mapped[np.argmax(outside)])
        raise SafelandError(f"{shown}: {_label('annotations', places[k], kept[k])} has bbox {_show(kept[k]['bbox'])},"
                            f" which lies wholly outside its {widths[img[k]]:g}x{heights[img[k]]:g} px image "
                            f"{files[img[k]]}; fix the box or the image's width and height")
    names_of = sorted({source[c] for c in source if lut[c] < 0})
    code = {c: names_of.index(source[c]) for c in source if lut[c] < 0}
    unmapped = np.flatnonzero(cls < 0)
    dropped = Counter()
    if len(unmapped):  # (image, dropped class name) -> boxes, counted by numpy
        codes = np.fromiter(map(code.__getitem__, (cat_ids[k] for k in unmapped.tolist())), np.int64, len(unmapped))
        pairs, counts = np.unique(img[unmapped] * len(names_of) + codes, return_counts=True)
        dropped.update({(int(p // len(names_of)), names_of[p % len(names_of)]): int(n)
                        for p, n in zip(pairs.tolist(), counts.tolist())})
    return _group_by_image(Path(images_dir), files, widths, heights, img, cls, xyxy, past, mapped, dropped)


def _group_by_image(images_dir: Path, files, widths, heights, img, cls, xyxy, past, mapped,
                    dropped_pairs: Counter) -> list[DetectionSample]:
    """One sample per image, its boxes in file order; `dropped_pairs`: (image index, class name) -> boxes."""
    n = len(files)
    where = img[mapped]
    order = np.argsort(where, kind="stable")
    bounds = np.cumsum(np.bincount(where, minlength=n))[:-1]
    boxes = np.split(xyxy[order].astype(np.float32), bounds)
    classes = np.split(cls[mapped][order], bounds)
    clipped = np.bincount(where, weights=past, minlength=n).astype(np.int64)
    dropped = [Counter() for _ in range(n)]
    for (k, name), count in dropped_pairs.items():
        dropped[k][name] = count
    return [DetectionSample(images_dir / files[k], boxes[k], classes[k], group="",
                            width=int(widths[k]) if np.isfinite(widths[k]) else None,
                            height=int(heights[k]) if np.isfinite(heights[k]) else None,
                            dropped=dropped[k], clipped=int(clipped[k])) for k in range(n)]


def _image_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTS)


def _image_size(path: Path) -> tuple[int, int]:
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.size
    except OSError as exc:
        raise SafelandError(f"{path}: cannot read the image ({exc})") from None


def read_yolo(folder: str | os.PathLike, class_names: list[str] | None = None) -> list[DetectionSample]:
    """Samples of a YOLO folder: `images/` and `labels/` (one `class cx cy w h` line per box, normalised).

    Class names come from `class_names` (index = YOLO class id) or from the folder's `data.yaml` / `classes.txt`.
    An image without a label file is a negative.
    """
    root = Path(folder)
    img_dir, lbl_dir = root / "images", root / "labels"
    if not img_dir.is_dir() or not lbl_dir.is_dir():
        raise SafelandError(f"{root}: a YOLO folder needs images/ and labels/ subfolders")
    if class_names is None:
        class_names = _yolo_names(root)
    out = []
    for img in _image_files(img_dir):
        w, h = _image_size(img)
        boxes, cids, dropped = [], [], Counter()
        lbl = lbl_dir / f"{img.stem}.txt"
        lines = lbl.read_text(encoding="utf-8").splitlines() if lbl.is_file() else []
        for n, line in enumerate(lines, 1):
            parts = line.split()
            if not parts:
                continue
            try:
                k = int(parts[0])
                cx, cy, bw, bh = (float(v) for v in parts[1:5])
                if len(parts) < 5:
                    raise ValueError
            except ValueError:
                raise SafelandError(f"{lbl}:{n}: expected 'class cx cy w h' (normalised), got {line.strip()!r}") from None
            name = class_names[k] if 0 <= k < len(class_names) else str(k)
            cid = class_id(name)
            if cid is None:
                dropped[name] += 1
                continue
            boxes.append([(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h])
            cids.append(cid)
        b = np.clip(np.asarray(boxes, np.float32).reshape(-1, 4), 0, [w, h, w, h]).astype(np.float32)
        out.append(DetectionSample(img, b, np.asarray(cids, np.int64), width=w, height=h, dropped=dropped))
    return out


def _yolo_names(root: Path) -> list[str]:
    import yaml

    if (root / "data.yaml").is_file():
        try:
            names = (yaml.safe_load((root / "data.yaml").read_text(encoding="utf-8")) or {}).get("names")
        except yaml.YAMLError:
            raise SafelandError(f"{root / 'data.yaml'}: not valid YAML") from None
        if isinstance(names, dict):
            return [str(names[k]) for k in sorted(names)]
        if isinstance(names, list):
            return [str(n) for n in names]
    if (root / "classes.txt").is_file():
        return [ln.strip() for ln in (root / "classes.txt").read_text(encoding="utf-8").splitlines() if ln.strip()]
    raise SafelandError(f"{root}: no class names; add data.yaml (names: [...]) or classes.txt, or pass class_names")


# VisDrone-DET object categories (README of the VisDrone toolkit). 0 = ignored region, 11 = others: dropped.
VISDRONE_NAMES = ("ignored", "pedestrian", "people", "bicycle", "car", "van", "truck", "tricycle",
                  "awning-tricycle", "bus", "motor", "others")


def read_visdrone(folder: str | os.PathLike) -> list[DetectionSample]:
    """Samples of a VisDrone-DET folder: `images/` and `annotations/` lines
    `left,top,width,height,score,category,truncation,occlusion` (score 0 marks an ignored region: dropped)."""
    root = Path(folder)
    img_dir, ann_dir = root / "images", root / "annotations"
    if not img_dir.is_dir() or not ann_dir.is_dir():
        raise SafelandError(f"{root}: a VisDrone folder needs images/ and annotations/ subfolders")
    out = []
    for img in _image_files(img_dir):
        ann = ann_dir / f"{img.stem}.txt"
        boxes, cids, dropped = [], [], Counter()
        lines = ann.read_text(encoding="utf-8").splitlines() if ann.is_file() else []
        for n, line in enumerate(lines, 1):
            parts = [p for p in re.split(r"[,\s]+", line.strip()) if p]
            if not parts:
                continue
            try:
                x, y, w, h = (float(v) for v in parts[:4])
                score, cat = int(parts[4]), int(parts[5])
            except (ValueError, IndexError):
                raise SafelandError(f"{ann}:{n}: expected 'left,top,width,height,score,category,...', got "
                                    f"{line.strip()!r}") from None
            name = VISDRONE_NAMES[cat] if 0 <= cat < len(VISDRONE_NAMES) else str(cat)
            cid = class_id(name) if score != 0 else None
            if cid is None or w <= 0 or h <= 0:
                dropped[name] += 1
                continue
            boxes.append([x, y, x + w, y + h])
            cids.append(cid)
        out.append(DetectionSample(img, np.asarray(boxes, np.float32).reshape(-1, 4), np.asarray(cids, np.int64),
                                   dropped=dropped))
    return out


# AeroScapes mask ids -> source names (1 person, 2 bike, 3 car); every other class is not an agent.
AEROSCAPES_AGENTS = {1: "person", 2: "bike", 3: "car"}


def mask_boxes(mask: np.ndarray, agents: dict[int, str] = AEROSCAPES_AGENTS,
               min_area_px: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Approximate boxes from a class-id mask: one box per 8-connected region of each agent class.

    Approximate by construction: touching people merge into one box, an occluded car may split in two, and
    regions under `min_area_px` pixels are dropped (label noise at the edges of larger regions).
    """
    import cv2

    boxes, cids = [], []
    for mask_id, name in agents.items():
        cid = class_id(name)
        binary = (mask == mask_id).astype(np.uint8)
        if cid is None or not binary.any():
            continue
        n, _, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
        for x, y, w, h, area in stats[1:]:
            if area >= min_area_px:
                boxes.append([x, y, x + w, y + h])
                cids.append(cid)
    if not boxes:
        return _empty()
    return np.asarray(boxes, np.float32), np.asarray(cids, np.int64)


def read_aeroscapes_boxes(root: str | os.PathLike) -> list[DetectionSample]:
    """Samples of AeroScapes (shared or official layout) with boxes from its masks (see `mask_boxes`)."""
    from safeland.training.datasets import create_reader
    from safeland.io import read_label_image

    reader = create_reader("aeroscapes", Path(root))
    out = []
    for s in reader.all_samples():
        boxes, cids = mask_boxes(read_label_image(s.mask_path))
        out.append(DetectionSample(Path(s.image_path), boxes, cids, group=s.sequence or s.id))
    return out


# ------------------------------------------------------------------------------- the shared sets' splits

SHARED_SETS = ("semantic_drone", "cats_cars", "sar_beaches", "aeroscapes", "tiny_people", "car_lot")


def _split_semantic_drone(s: DetectionSample) -> str:
    # the segmentation data's id blocks: [100k, +80) train, [+80, +90) val, [+90, +100) test
    from safeland.training.datasets.readers import SemanticDroneReader

    pos = int(re.search(r"\d+", s.id).group()) % (10 * SemanticDroneReader.BLOCK)
    return "train" if pos < 80 else "val" if pos < 90 else "test"


def _split_cats_cars(s: DetectionSample) -> str:
    # g<G>_: one fixed place of the first drone's video per group; drone2_<n>: runs of 200 frame numbers
    m = re.match(r"g(\d+)_", s.id)
    if m:
        return {5: "val", 6: "test"}.get(int(m.group(1)), "train")
    n = int(re.search(r"(\d+)$", s.id).group(1))
    return "train" if n < 400 else "val" if n < 500 else "test"


def _split_sar_beaches(s: DetectionSample) -> str:
    # consecutive ids are mostly one clip: five blocks of 22 ids (see _group), 3 train / 1 val / 1 test
    block = (_number(s) - 1) // 22
    return "train" if block <= 2 else "val" if block == 3 else "test"


def _split_tiny_people(s: DetectionSample) -> str:
    # the export's own test frames are test; its valid frames, in blocks of 10 ids (near frames of one clip): every
    # fifth block val, the others train
    if s.id.startswith("test"):
        return "test"
    return "val" if (_number(s) // 10) % 5 == 4 else "train"


def _split_by_photo(s: DetectionSample) -> str:
    # car_lot: the three augmented copies of one photo share its group (the photo's name); 8 / 1 / 1 by its hash
    bucket = zlib.crc32(s.group.encode()) % 10
    return "train" if bucket < 8 else "val" if bucket == 8 else "test"


def _photo_names(root: Path) -> dict[str, str]:
    """car_lot: image stem -> the photo it was augmented from (the export's `source_name` before ".rf.")."""
    images = json.loads((root / "instances.json").read_text(encoding="utf-8")).get("images") or []
    return {Path(str(i.get("file_name"))).stem: str(i.get("source_name") or i.get("file_name")).split(".rf.")[0]
            for i in images if isinstance(i, dict)}


def _number(s: DetectionSample) -> int:
    return int(re.findall(r"\d+", s.id)[-1])


def _group(s: DetectionSample, name: str) -> str:
    if name == "cats_cars":
        m = re.match(r"(g\d+)_", s.id)
        return m.group(1) if m else f"drone2_{_number(s) // 100}"
    if name == "sar_beaches":
        return f"block{(_number(s) - 1) // 22}"
    if name == "tiny_people":  # the export's valid and test frames are numbered apart
        return f"{s.id.split('_')[0]}_block{_number(s) // 10}"
    return f"block{_number(s) // 10}"


def shared_detection_samples(name: str, root: str | os.PathLike, split: str = "train") -> list[DetectionSample]:
    """Samples of one shared detection set in `split` ("train", "val", "test" or "all"); see docs/detection.md.

    Sets: "semantic_drone" (ICG person_boxes.json), "cats_cars", "sar_beaches", "tiny_people", "car_lot"
    (detection/<set>/instances.json, `root` = the set's folder; car_lot split by photo, its augmented copies
    together) and "aeroscapes" (boxes from masks; its fixed sequence split).
    """
    root = Path(root)
    if split not in ("train", "val", "test", "all"):
        raise SafelandError(f"split must be one of train, val, test, all; got {split!r}")
    if name == "aeroscapes":
        from safeland.training.datasets.readers import AeroScapesReader

        samples = read_aeroscapes_boxes(root)
        table = AeroScapesReader.FIXED_SPLITS
        return [s for s in samples if split == "all" or table.get(s.group, "train") == split]
    if name == "semantic_drone":
        samples, rule = read_coco(root / "person_boxes.json", root / "images"), _split_semantic_drone
    elif name in ("cats_cars", "sar_beaches", "tiny_people", "car_lot"):
        samples = read_coco(root / "instances.json", root / "images")
        rule = {"cats_cars": _split_cats_cars, "sar_beaches": _split_sar_beaches, "tiny_people": _split_tiny_people,
                "car_lot": _split_by_photo}[name]
        if name == "car_lot":
            photos = _photo_names(root)
            for s in samples:
                s.group = photos.get(s.id, s.id)
            return [s for s in samples if split == "all" or rule(s) == split]
    else:
        raise SafelandError(f"unknown detection set {name!r}; choose one of: {', '.join(SHARED_SETS)}")
    for s in samples:
        s.group = _group(s, name)
    return [s for s in samples if split == "all" or rule(s) == split]


__all__ = ["DetectionSample", "read_coco", "coco_samples", "fit_to_image", "MAX_BOX_PX", "read_yolo", "read_visdrone", "mask_boxes", "read_aeroscapes_boxes",
           "shared_detection_samples", "SHARED_SETS", "CLASSES", "VISDRONE_NAMES"]
