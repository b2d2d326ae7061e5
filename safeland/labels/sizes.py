"""A labelled image's ground resolution, estimated from objects of known physical size in its class mask.

Where a dataset states no altitude or lens, the labelled cars and people say how much ground a pixel covers: a
car is about 4.5 m long and a person about 0.5 m across from above, whatever the camera. The estimate is the
stated size over the median of the objects' lengths in pixels, each length a side of the minimum-area rectangle
around one connected region of the class (a car's long side, a person's short side). Cars come first (they are large, rigid and seen whole from
above); people are used only where fewer than `MIN_OBJECTS` cars are measured. Regions that touch the image
border (cut off) or are smaller than the class' minimum area (fragments) are left out.

Its error, measured where the truth is known (the simulator's frames): docs/ground_scale.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from safeland.labels.convert import class_pixels
from safeland.labels.labelmap import get_label_map

# Physical length in metres of each kind of object, seen from above, and the label-map class names that are it.
OBJECT_LENGTH_M = {"car": 4.5, "person": 0.5}
# Which side of its rectangle is that length: a car's long side; a person's short side (the shoulders), since away
# from the image centre a standing person leans out and the long side grows with the person's height.
OBJECT_SIDE = {"car": "long", "person": "short"}
OBJECT_CLASSES = {"car": ("car", "vehicle"), "person": ("person", "pedestrian", "people")}
MIN_AREA_PX = {"car": 400, "person": 30}  # smaller regions are fragments or too few pixels to measure
MIN_OBJECTS = 3  # cars measured before people are ignored


def object_lengths_px(present: np.ndarray, min_area_px: int, side: str = "long") -> list[float]:
    """The `side` ("long" or "short") in pixels of the minimum-area rectangle of every connected region of
    `present` (bool (H, W)) of at least `min_area_px` pixels that does not touch the image border."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(present.astype(np.uint8), connectivity=8)
    h, w = present.shape
    out = []
    for i in range(1, n):
        x, y, bw, bh, area = stats[i]
        if area < min_area_px or x == 0 or y == 0 or x + bw >= w or y + bh >= h:
            continue
        ys, xs = np.nonzero(lab[y:y + bh, x:x + bw] == i)
        (_, _), (rw, rh), _ = cv2.minAreaRect(np.c_[xs, ys].astype(np.float32))
        out.append(float(max(rw, rh) if side == "long" else min(rw, rh)))
    return out


@dataclass(frozen=True)
class SizeEstimate:
    """A ground resolution read off labelled objects: `gsd_m` (None when too few were measured), what it was
    read from (`kind`: "car" or "person"), how many objects and their median length in pixels."""

    gsd_m: float | None
    kind: str | None
    objects: int
    median_px: float | None


def _class_masks(mask: np.ndarray, label_map: str) -> dict[str, np.ndarray]:
    lm = get_label_map(label_map)
    out = {}
    for kind, names in OBJECT_CLASSES.items():
        found = [c for c in lm.classes if c.name.lower() in names]
        if found:
            out[kind] = np.logical_or.reduce([class_pixels(mask, c) for c in found])
    return out


def object_lengths(masks, label_map: str) -> dict[str, list[float]]:
    """{"car": [...], "person": [...]} lengths in pixels over class masks (arrays or paths) of one label map."""
    from safeland.io import read_label_image

    lengths: dict[str, list[float]] = {k: [] for k in OBJECT_LENGTH_M}
    for m in masks:
        arr = read_label_image(m) if not isinstance(m, np.ndarray) else m
        for kind, present in _class_masks(arr, label_map).items():
            lengths[kind] += object_lengths_px(present, MIN_AREA_PX[kind], OBJECT_SIDE[kind])
    return lengths


def estimate_gsd(masks, label_map: str) -> SizeEstimate:
    """The ground resolution of images whose class masks (arrays or paths, one label map) are `masks`, all taken
    to share one ground resolution (one image, or the frames of one sequence)."""
    lengths = object_lengths(masks, label_map)
    for kind in ("car", "person"):
        if len(lengths[kind]) >= (MIN_OBJECTS if kind == "car" else 1):
            med = float(np.median(lengths[kind]))
            return SizeEstimate(OBJECT_LENGTH_M[kind] / med, kind, len(lengths[kind]), med)
    return SizeEstimate(None, None, 0, None)
