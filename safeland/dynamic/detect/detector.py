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

from safeland.dynamic.detect.base import DEFAULT_INPUT_PX, NMS_IOU, FrameDetector, to_detections
from safeland.dynamic.detect.export import OnnxDetectorRunner, cached_detector_runner
from safeland.dynamic.detect.runners import TorchDetectorRunner, decode_numpy, require_detector, trained_input_px
from safeland.dynamic.detect.yolo import YoloDetector
from safeland.errors import SafelandError
from safeland.ground import ModelGround
from safeland.io import WEIGHTS_DIR
from safeland.labels.agents import CLASSES

if TYPE_CHECKING:  # the annotations only; supervision is imported where it is used
    import supervision as sv

DEFAULT_DETECTOR = WEIGHTS_DIR / "detector.pt"


def _ceil32(n: int) -> int:
    return max(32, -(-int(n) // 32) * 32)


class Detector(FrameDetector):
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
                 max_det: int = 300, ground: ModelGround | None = None) -> None:
        super().__init__(classes, input_px=input_px, conf=conf, ground=ground)
        self.runner, self.max_det = runner, int(max_det)

    @classmethod
    def load(cls, model: str | os.PathLike = "default", *, backend: str = "torch", threads: int | None = None,
             input_px: int | None = None, conf: float = 0.3) -> "Detector":
        """A detector from a checkpoint ("default" = the shipped one), a `.onnx` file, or "yolo:PATH.pt".

        Raises:
            SafelandError: missing/corrupt file, a checkpoint that holds no detector, or a missing extra.
        """
        text = str(model)
        if text.startswith("yolo:"):
            return YoloDetector(text[5:], conf=conf, input_px=input_px or DEFAULT_INPUT_PX)
        if backend not in ("torch", "onnx"):
            raise SafelandError(f"backend must be 'torch' or 'onnx', got {backend!r}")
        if text.endswith(".onnx"):
            return cls._from_onnx(OnnxDetectorRunner(text, threads=threads), input_px, conf)
        path = DEFAULT_DETECTOR if text == "default" else Path(text)
        if text == "default" and not path.is_file():
            raise SafelandError(f"the shipped detector {path} is missing from this install; reinstall safeland or "
                                "pass a detector checkpoint")
        if backend == "onnx":  # exported once, then read from the export cache (no torch import on a hit)
            return cls._from_onnx(cached_detector_runner(path, threads=threads), input_px, conf)
        from safeland.models import load_model

        net, ckpt = load_model(path, return_checkpoint=True)
        require_detector(net, ckpt)
        return cls(TorchDetectorRunner(net, threads=threads), net.classes, input_px=input_px or trained_input_px(ckpt),
                   conf=conf, ground=ModelGround.from_record((ckpt.get("extra") or {}).get("ground")))

    @classmethod
    def _from_onnx(cls, runner, input_px: int | None, conf: float) -> "Detector":
        """A detector around an ONNX runner: classes and whole-frame size from the file's metadata."""
        meta = runner.metadata
        return cls(runner, meta.get("classes") or CLASSES,
                   input_px=input_px or int(meta.get("input_px") or DEFAULT_INPUT_PX), conf=conf,
                   ground=ModelGround.from_record(meta.get("ground")))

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
        det = to_detections(boxes[keep], scores[keep], cids[keep], self.classes)
        return self._sorted(det.with_nms(threshold=NMS_IOU, class_agnostic=False)) if len(det) else det
