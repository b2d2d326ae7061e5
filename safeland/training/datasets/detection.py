"""Detection ground truth: COCO JSON, YOLO txt folders, VisDrone txt and AeroScapes masks, as one sample type.

Every reader returns `DetectionSample`s with boxes as float32 (N, 4) `xyxy` pixel edges and `class_ids` into
`safeland.dynamic.detect.CLASSES` (source names mapped by `classes.SOURCE_CLASSES`; unmapped classes are dropped and
counted in the reader's `dropped` result). Splits of the shared sets go by group (sequence, video place, id block),
never by frame: `shared_detection_samples(name, root, split)`.
"""

from __future__ import annotations

import json
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safeland.labels.agents import CLASSES, class_id
from safeland.errors import SafelandError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


@dataclass
class DetectionSample:
    """One image's boxes. `group`: the split unit it belongs to (sequence, place, id block)."""

    image_path: Path
    boxes: np.ndarray  # float32 (N, 4) x1, y1, x2, y2 in pixels
    class_ids: np.ndarray  # int64 (N,) indices into CLASSES
    group: str = ""
    width: int | None = None
    height: int | None = None
    dropped: Counter = field(default_factory=Counter)  # source class name -> boxes not mapped onto CLASSES

    @property
    def id(self) -> str:
        return self.image_path.stem


def _empty() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((0, 4), np.float32), np.zeros((0,), np.int64)


def _load_json(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except OSError as exc:
        raise SafelandError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SafelandError(f"{path}: not valid JSON ({exc}); give a COCO instances file") from None
    return data


def read_coco(json_path: str | os.PathLike, images_dir: str | os.PathLike | None = None) -> list[DetectionSample]:
    """Samples of a COCO detection file (`images`, `annotations` with `bbox` [x, y, w, h], `categories`).

    Args:
        json_path: the instances file.
        images_dir: folder of the images; default `images/` beside the file when it exists, else its folder.
    Crowd boxes are dropped. Images without a box are kept (negatives).
    """
    path = Path(json_path)
    data = _load_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("images"), list) or \
            not isinstance(data.get("annotations", []), list):
        raise SafelandError(f"{path}: not a COCO detection file (needs lists 'images' and 'annotations')")
    if images_dir is None:
        images_dir = path.parent / "images" if (path.parent / "images").is_dir() else path.parent
    images_dir = Path(images_dir)
    names = {c.get("id"): str(c.get("name", "")) for c in data.get("categories", []) if isinstance(c, dict)}
    per_image: dict = {}
    try:
        for im in data["images"]:
            per_image[im["id"]] = (im, [], [], Counter())
        for a in data.get("annotations", []):
            if a.get("iscrowd"):
                continue
            im_id = a["image_id"]
            if im_id not in per_image:
                raise SafelandError(f"{path}: annotation {a.get('id')} names image_id {im_id}, which is not listed")
            x, y, w, h = (float(v) for v in a["bbox"])
            source = names.get(a["category_id"], str(a["category_id"]))
            cid = class_id(source)
            if cid is None:
                per_image[im_id][3][source] += 1
                continue
            if not (w > 0 and h > 0 and np.isfinite([x, y, w, h]).all()):
                raise SafelandError(f"{path}: annotation {a.get('id')} has a box of no area or non-finite "
                                    f"values {a['bbox']}")
            per_image[im_id][1].append([x, y, x + w, y + h])
            per_image[im_id][2].append(cid)
    except (KeyError, TypeError, ValueError) as exc:
        raise SafelandError(f"{path}: malformed COCO entry ({type(exc).__name__}: {exc}); every image needs "
                            "id and file_name, every annotation image_id, category_id and bbox [x, y, w, h]") from None
    out = []
    for im, boxes, cids, dropped in per_image.values():
        b = np.asarray(boxes, np.float32).reshape(-1, 4)
        out.append(DetectionSample(images_dir / str(im["file_name"]), b, np.asarray(cids, np.int64), group="",
                                   width=im.get("width"), height=im.get("height"), dropped=dropped))
    return out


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

SHARED_SETS = ("semantic_drone", "cats_cars", "sar_beaches", "aeroscapes")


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


def _number(s: DetectionSample) -> int:
    return int(re.findall(r"\d+", s.id)[-1])


def _group(s: DetectionSample, name: str) -> str:
    if name == "cats_cars":
        m = re.match(r"(g\d+)_", s.id)
        return m.group(1) if m else f"drone2_{_number(s) // 100}"
    if name == "sar_beaches":
        return f"block{(_number(s) - 1) // 22}"
    return f"block{_number(s) // 10}"


def shared_detection_samples(name: str, root: str | os.PathLike, split: str = "train") -> list[DetectionSample]:
    """Samples of one shared detection set in `split` ("train", "val", "test" or "all"); see docs/detection.md.

    Sets: "semantic_drone" (ICG person_boxes.json), "cats_cars", "sar_beaches" (detection/<set>/instances.json,
    `root` = the set's folder) and "aeroscapes" (boxes from masks; its fixed sequence split).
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
    elif name in ("cats_cars", "sar_beaches"):
        samples = read_coco(root / "instances.json", root / "images")
        rule = _split_cats_cars if name == "cats_cars" else _split_sar_beaches
    else:
        raise SafelandError(f"unknown detection set {name!r}; choose one of: {', '.join(SHARED_SETS)}")
    for s in samples:
        s.group = _group(s, name)
    return [s for s in samples if split == "all" or rule(s) == split]


__all__ = ["DetectionSample", "read_coco", "read_yolo", "read_visdrone", "mask_boxes", "read_aeroscapes_boxes",
           "shared_detection_samples", "SHARED_SETS", "CLASSES", "VISDRONE_NAMES"]
