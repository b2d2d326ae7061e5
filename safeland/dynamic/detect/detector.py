"""`Detector`: an RGB frame in, `supervision.Detections` out (boxes xyxy float pixels, confidence, class_id,
and the class names in `data["class_name"]`), the one detection type from detector to tracker.

Two ways to look at a frame:
- whole frame: resized so its long side is `input_px` (never enlarged), padded to a multiple of 32;
- sliced (SAHI's idea, through `supervision.InferenceSlicer`): native-resolution slices of `slice_px` with
  `overlap` between neighbours, plus the whole frame, merged with class-wise NMS. Small objects that the
  downscaled frame loses survive in the slices; large ones that a slice cuts are kept whole by the frame pass.

Backends: "torch" (the checkpoint) and "onnx" (onnxruntime; the ONNX file is exported from the checkpoint in
memory, or read from a `.onnx` path written by `safeland export --onnx`). An optional "yolo" backend wraps a
user's own ultralytics weights (`Detector.load("yolo:PATH.pt")`, extra `yolo`, AGPL-3.0).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from safeland.detect.classes import CLASSES
from safeland.errors import SafelandError

if TYPE_CHECKING:  # the annotations only; supervision is imported where it is used
    import supervision as sv

DEFAULT_DETECTOR = Path(__file__).resolve().parents[1] / "weights" / "detector.pt"
DEFAULT_INPUT_PX = 640
NMS_IOU = 0.5


def _ceil32(n: int) -> int:
    return max(32, -(-int(n) // 32) * 32)


def _detections(boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, classes) -> "sv.Detections":
    import supervision as sv

    class_ids = np.asarray(class_ids, dtype=int).reshape(-1)
    det = sv.Detections(xyxy=np.asarray(boxes, np.float32).reshape(-1, 4),
                        confidence=np.asarray(scores, np.float32).reshape(-1), class_id=class_ids)
    det.data["class_name"] = np.array([classes[c] for c in class_ids], dtype=object) if len(class_ids) else \
        np.array([], dtype=object)
    return det


class Detector:
    """People and vehicles in aerial images.

    Args:
        runner: callable float32 (1, 3, H, W) in [0, 1] -> (peaks (C, h, w), size (2, h, w), offset (2, h, w))
            numpy arrays, H and W multiples of 32 (see `Detector.load`).
        classes: class names in output order.
        input_px: long side of the whole-frame pass.
        conf: default confidence threshold.
        max_det: most boxes per pass.
    """

    def __init__(self, runner, classes=CLASSES, *, input_px: int = DEFAULT_INPUT_PX, conf: float = 0.3,
                 max_det: int = 300) -> None:
        check_conf(conf)
        if not (isinstance(input_px, int) and 32 <= input_px <= 8192):
            raise SafelandError(f"input_px must be an integer number of pixels in [32, 8192], got {input_px!r}")
        self.runner, self.classes = runner, tuple(classes)
        self.input_px, self.conf, self.max_det = int(input_px), float(conf), int(max_det)

    @classmethod
    def load(cls, model: str | os.PathLike = "default", *, backend: str = "torch", threads: int | None = None,
             input_px: int | None = None, conf: float = 0.3) -> "Detector":
        """A detector from a checkpoint ("default" = the shipped one), a `.onnx` file, or "yolo:PATH.pt".

        Raises:
            SafelandError: missing/corrupt file, a checkpoint that holds no detector, or a missing extra.
        """
        text = str(model)
        if text.startswith("yolo:"):
            from safeland.detect.yolo import YoloDetector

            return YoloDetector(text[5:], conf=conf, input_px=input_px or DEFAULT_INPUT_PX)
        if backend not in ("torch", "onnx"):
            raise SafelandError(f"backend must be 'torch' or 'onnx', got {backend!r}")
        if text.endswith(".onnx"):
            from safeland.detect.export import OnnxDetectorRunner

            return cls._from_onnx(OnnxDetectorRunner(text, threads=threads), input_px, conf)
        path = DEFAULT_DETECTOR if text == "default" else Path(text)
        if text == "default" and not path.is_file():
            raise SafelandError(f"the shipped detector {path} is missing from this install; reinstall safeland or "
                                "pass a detector checkpoint")
        if backend == "onnx":  # exported once, then read from the export cache (no torch import on a hit)
            from safeland.detect.export import cached_detector_runner

            return cls._from_onnx(cached_detector_runner(path, threads=threads), input_px, conf)
        from safeland.models import load_model

        net, ckpt = load_model(path, return_checkpoint=True)
        require_detector(net, ckpt)
        return cls(TorchDetectorRunner(net, threads=threads), net.classes, input_px=input_px or trained_input_px(ckpt),
                   conf=conf)

    @classmethod
    def _from_onnx(cls, runner, input_px: int | None, conf: float) -> "Detector":
        """A detector around an ONNX runner: classes and whole-frame size from the file's metadata."""
        meta = runner.metadata
        return cls(runner, meta.get("classes") or CLASSES,
                   input_px=input_px or int(meta.get("input_px") or DEFAULT_INPUT_PX), conf=conf)

    # ------------------------------------------------------------------------------------------- passes
    def detect(self, rgb: np.ndarray, *, conf: float | None = None, slice_px: int | None = None,
               overlap: float = 0.2) -> "sv.Detections":
        """Detections in an RGB uint8 (H, W, 3) frame, best first.

        Args:
            conf: confidence threshold (default: the detector's).
            slice_px: also look at native-resolution slices of this side (None = whole frame only).
            overlap: fraction of `slice_px` that neighbouring slices share, in [0, 0.9].
        """
        import supervision as sv

        rgb = check_frame(rgb)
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
        return self._sorted(_detections(merged.xyxy, merged.confidence if merged.confidence is not None else
                                        np.zeros(len(merged)), merged.class_id if merged.class_id is not None else
                                        np.zeros(len(merged), int), self.classes))

    def detect_frame(self, rgb: np.ndarray, *, conf: float, input_px: int | None) -> "sv.Detections":
        """One pass: the frame resized so its long side is at most `input_px` (None = native), padded to /32."""
        h, w = rgb.shape[:2]
        scale = 1.0 if input_px is None else min(1.0, input_px / max(h, w))
        if scale < 1.0:
            rgb = cv2.resize(rgb, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
        rh, rw = rgb.shape[:2]
        ph, pw = _ceil32(rh), _ceil32(rw)
        image = np.zeros((1, 3, ph, pw), np.float32)
        # straight into the padded input, no float copies of the frame (the same float32 division)
        np.divide(rgb.transpose(2, 0, 1), np.float32(255.0), out=image[0, :, :rh, :rw], dtype=np.float32)
        peak_map, size, offset = self.runner(image)
        boxes, scores, cids = decode_numpy(peak_map, size, offset, conf=conf, max_det=self.max_det)
        boxes /= np.float32(rw / w)
        boxes = np.clip(boxes, 0, [w, h, w, h]).astype(np.float32)
        keep = (boxes[:, 2] - boxes[:, 0] > 0.5) & (boxes[:, 3] - boxes[:, 1] > 0.5)
        det = _detections(boxes[keep], scores[keep], cids[keep], self.classes)
        return self._sorted(det.with_nms(threshold=NMS_IOU, class_agnostic=False)) if len(det) else det

    @staticmethod
    def _sorted(det):
        if len(det) == 0 or det.confidence is None:
            return det
        return det[np.argsort(-det.confidence, kind="stable")]


def require_detector(net, ckpt: dict) -> None:
    """Refuse a checkpoint that holds a safety model or a forecaster, naming its file."""
    if getattr(net, "output_kind", None) != "detections":
        raise SafelandError(f"{ckpt['path']}: holds a '{ckpt['spec']['name']}' model, not a detector; pass a "
                            "detector checkpoint (safeland train with task: detect)")


def trained_input_px(ckpt: dict) -> int:
    """The whole-frame size a detector checkpoint was trained for (its config's data.full_frame_px)."""
    data = (ckpt.get("config") or {}).get("data") or {}
    return int(data.get("full_frame_px") or DEFAULT_INPUT_PX)


class TorchDetectorRunner:
    """Runs a `CenterNetDetector` with PyTorch; returns the same arrays as the ONNX graph."""

    def __init__(self, model, threads: int | None = None) -> None:
        import torch

        if threads:
            torch.set_num_threads(int(threads))
        self.model = model.float().eval()

    def __call__(self, image: np.ndarray):  # noqa: D102
        import torch

        from safeland.models.centernet import peaks

        with torch.inference_mode():
            out = self.model(torch.from_numpy(image))
            return peaks(out["heat"])[0].numpy(), out["size"][0].numpy(), out["offset"][0].numpy()


def decode_numpy(peak_map: np.ndarray, size: np.ndarray, offset: np.ndarray, *, conf: float, max_det: int):
    """`safeland.models.centernet.decode_peaks` on numpy arrays (the ONNX runner's outputs)."""
    import torch

    from safeland.models.centernet import decode_peaks

    boxes, scores, cids = decode_peaks(torch.from_numpy(np.asarray(peak_map)), torch.from_numpy(np.asarray(size)),
                                       torch.from_numpy(np.asarray(offset)), conf=conf, max_det=max_det)
    return boxes.numpy(), scores.numpy(), cids.numpy()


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
