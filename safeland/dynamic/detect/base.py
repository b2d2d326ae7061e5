"""`FrameDetector`: what every detector shares (the CenterNet of `detector`, a user's YOLO of `yolo`).

A subclass looks at one frame (`detect_frame`); `detect` adds the sliced view (SAHI's idea, through
`supervision.InferenceSlicer`): native-resolution slices of `slice_px` with `overlap` between neighbours,
plus the whole frame, merged with class-wise NMS. Small objects that the downscaled frame loses survive in the
slices; large ones that a slice cuts are kept whole by the frame pass.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.ground import ModelGround
from safeland.types import check_gsd
from safeland.labels.agents import CLASSES

if TYPE_CHECKING:  # the annotations only; supervision is imported where it is used
    import supervision as sv

DEFAULT_INPUT_PX = 640
NMS_IOU = 0.5
# slice_px="auto": native slices of the input size only for frames whose long side exceeds this many input sizes
# (4K frames); chosen on validation (docs/ground_scale.md: whole frames up to 1920 px scored higher than sliced ones).
AUTO_SLICE_FACTOR = 3


def to_detections(boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, classes) -> "sv.Detections":
    import supervision as sv

    class_ids = np.asarray(class_ids, dtype=int).reshape(-1)
    det = sv.Detections(xyxy=np.asarray(boxes, np.float32).reshape(-1, 4),
                        confidence=np.asarray(scores, np.float32).reshape(-1), class_id=class_ids)
    det.data["class_name"] = np.array([classes[c] for c in class_ids], dtype=object) if len(class_ids) else \
        np.array([], dtype=object)
    return det


class FrameDetector:
    """People and vehicles in aerial images, one pass a frame (`detect_frame`, defined by each subclass).

    Args:
        classes: class names in output order.
        input_px: long side of the whole-frame pass.
        conf: default confidence threshold.
        ground: the ground resolutions the model knows (`safeland.ground.ModelGround`, from its checkpoint);
            with it, `detect(..., gsd_m=)` resamples a frame to the working resolution first.
    """

    def __init__(self, classes=CLASSES, *, input_px: int = DEFAULT_INPUT_PX, conf: float = 0.3,
                 ground: ModelGround | None = None) -> None:
        check_conf(conf)
        if not (isinstance(input_px, int) and 32 <= input_px <= 8192):
            raise SafelandError(f"input_px must be an integer number of pixels in [32, 8192], got {input_px!r}")
        self.classes, self.input_px, self.conf = tuple(classes), int(input_px), float(conf)
        self.ground = ground

    def detect(self, rgb: np.ndarray, *, conf: float | None = None, slice_px: int | None = None,
               overlap: float = 0.2, gsd_m: float | None = None) -> "sv.Detections":
        """Detections in an RGB uint8 (H, W, 3) frame, best first.

        Args:
            conf: confidence threshold (default: the detector's).
            slice_px: also look at native-resolution slices of this side (None = whole frame only; "auto" = slices
                of the input size for frames longer than `AUTO_SLICE_FACTOR` input sizes).
            overlap: fraction of `slice_px` that neighbouring slices share, in [0, 0.9].
            gsd_m: the frame's ground resolution in metres per pixel, where known. With a model that records
                its working resolution, the frame is resampled to it (people and cars then appear at the sizes
                the model learnt, whatever the altitude), looked at whole and in slices of the model's input
                size (`slice_px` or `input_px`), and the boxes are mapped back to the frame's pixels.
        """
        import supervision as sv

        if gsd_m is not None and self.ground is not None:
            return self._detect_at_ground(check_frame(rgb), check_gsd("gsd_m", gsd_m), conf, slice_px, overlap)
        rgb = check_frame(rgb)
        if slice_px == "auto":
            slice_px = self.input_px if max(rgb.shape[:2]) > AUTO_SLICE_FACTOR * self.input_px else None
        conf = self.conf if conf is None else check_conf(conf)
        whole = self.detect_frame(rgb, conf=conf, input_px=self.input_px)
        if slice_px is None:
            return whole
        check_slicing(slice_px, overlap)
        h, w = rgb.shape[:2]
        if max(h, w) <= self.input_px:  # the whole-frame pass already runs at native resolution
            return whole
        step_overlap = int(round(slice_px * overlap))
        slicer = sv.InferenceSlicer(callback=lambda tile: self.detect_frame(tile, conf=conf, input_px=None),
                                    slice_wh=(int(slice_px), int(slice_px)), overlap_wh=(step_overlap, step_overlap),
                                    overlap_filter="non_max_suppression", iou_threshold=NMS_IOU)
        sliced = slicer(rgb)
        merged = sv.Detections.merge([whole, sliced])
        if len(merged):
            merged = merged.with_nms(threshold=NMS_IOU, class_agnostic=False)
        # names again from the ids: supervision's merge drops the data of empty parts
        return self._sorted(to_detections(merged.xyxy, merged.confidence if merged.confidence is not None else
                                        np.zeros(len(merged)), merged.class_id if merged.class_id is not None else
                                        np.zeros(len(merged), int), self.classes))

    def detect_frame(self, rgb: np.ndarray, *, conf: float, input_px: int | None) -> "sv.Detections":
        """One pass: the frame resized so its long side is at most `input_px` (None = native)."""
        raise NotImplementedError

    def _detect_at_ground(self, rgb: np.ndarray, gsd_m: float, conf, slice_px, overlap) -> "sv.Detections":
        h, w = rgb.shape[:2]
        s = self.ground.resize_factor(gsd_m)
        size = (max(8, round(w * s)), max(8, round(h * s)))
        seen = rgb if size == (w, h) else cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if s < 1 else
                                                     cv2.INTER_LINEAR)
        det = self.detect(seen, conf=conf, slice_px=self.input_px if slice_px in (None, "auto") else slice_px,
                          overlap=overlap)
        if len(det) and size != (w, h):
            boxes = np.clip(det.xyxy / np.array([size[0] / w, size[1] / h] * 2, np.float32), 0, [w, h, w, h])
            det = to_detections(boxes, det.confidence, det.class_id, self.classes)
        return det

    @staticmethod
    def _sorted(det):
        if len(det) == 0 or det.confidence is None:
            return det
        return det[np.argsort(-det.confidence, kind="stable")]


def check_conf(conf) -> float:
    """A confidence threshold in (0, 1]."""
    if not (isinstance(conf, (int, float)) and 0.0 < float(conf) <= 1.0):
        raise SafelandError(f"conf must be a number in (0, 1], got {conf!r}")
    return float(conf)


def check_slicing(slice_px, overlap) -> None:
    """Slice side in [64, 4096] pixels and overlap in [0, 0.9]."""
    if not (isinstance(slice_px, int) and 64 <= slice_px <= 4096):
        raise SafelandError(f"slice_px must be an integer number of pixels in [64, 4096], got {slice_px!r}")
    if not (isinstance(overlap, (int, float)) and 0.0 <= float(overlap) <= 0.9):
        raise SafelandError(f"overlap must be a fraction in [0, 0.9], got {overlap!r}")


def check_frame(rgb) -> np.ndarray:
    """An RGB uint8 (H, W, 3) array of at least 8x8 pixels."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] < 8 or rgb.shape[1] < 8:
        raise SafelandError(f"a frame must be an RGB array (H, W, 3) of at least 8x8 pixels, got shape {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise SafelandError(f"a frame must be uint8 RGB (0..255), got dtype {rgb.dtype}")
    return rgb
