"""Optional backend for a user's own ultralytics YOLO weights: `Detector.load("yolo:PATH.pt")` (extra `yolo`).

ultralytics is AGPL-3.0, so it stays out of safeland's core and is imported only here. Its `.pt` files are
Python pickles that ultralytics itself unpickles: load only weights you trained or trust (an exported `.onnx`
from `yolo export format=onnx` also loads, through ultralytics, without unpickling). The model's class names
map onto safeland's classes by `safeland.labels.agents.SOURCE_CLASSES` (COCO's person, bicycle, motorcycle,
car, bus and truck all map); boxes of other classes are dropped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from safeland.labels.agents import CLASSES, class_id
from safeland.dynamic.detect.base import FrameDetector, to_detections
from safeland.errors import SafelandError, missing_extra


class YoloDetector(FrameDetector):
    """A detector whose passes run an ultralytics model (same slicing, same output type)."""

    def __init__(self, weights: str, *, conf: float = 0.3, input_px: int = 640) -> None:
        try:
            from ultralytics import YOLO
        except ImportError:
            raise missing_extra("ultralytics", "yolo") from None
        path = Path(weights)
        if not (path.is_file() or path.suffix == ".yaml"):
            raise SafelandError(f"{path}: no such YOLO weights file; give yolo:PATH to your .pt or .onnx weights")
        try:
            self.model = YOLO(str(path))
        except Exception as exc:  # noqa: BLE001 - ultralytics raises many kinds of errors for bad files
            raise SafelandError(f"{path}: ultralytics cannot load it ({type(exc).__name__}: {exc})") from None
        names = self.model.names
        names = names if isinstance(names, dict) else dict(enumerate(names))
        self._map = {int(k): class_id(str(v)) for k, v in names.items()}
        super().__init__(CLASSES, input_px=int(input_px), conf=conf)

    def detect_frame(self, rgb: np.ndarray, *, conf: float, input_px: int | None):  # noqa: D102
        h, w = rgb.shape[:2]
        size = int(max(h, w) if input_px is None else min(input_px, max(h, w)))
        result = self.model.predict(np.ascontiguousarray(rgb[..., ::-1]), conf=conf, imgsz=-(-size // 32) * 32,
                                    verbose=False)[0]
        boxes = result.boxes
        xyxy = boxes.xyxy.cpu().numpy().astype(np.float32).reshape(-1, 4)
        scores = boxes.conf.cpu().numpy().astype(np.float32).reshape(-1)
        ours = np.array([self._map.get(int(c)) for c in boxes.cls.cpu().numpy()], dtype=object).reshape(-1)
        keep = np.array([c is not None for c in ours], dtype=bool)
        return to_detections(xyxy[keep], scores[keep], ours[keep].astype(int), self.classes)
