"""People and vehicles in aerial images (thesis Ch. 5.2.1): the first link of the dynamic pipeline.

    from safeland.dynamic.detect import Detector
    detector = Detector.load("default")                   # the shipped CenterNet (EfficientNet-Lite0)
    dets = detector.detect(rgb, slice_px=640)             # supervision.Detections: xyxy, confidence, class_id
    dets.data["class_name"]                               # "person", "two_wheeler", "vehicle", "large_vehicle"

`base` (`FrameDetector`: the checks and the sliced view every detector shares), `detector` (the shipped
CenterNet: `Detector`), `runners` (the PyTorch runner and the decoding of its outputs), `export` (ONNX), `yolo`
(a user's ultralytics weights), `evaluate` (COCO mAP with pycocotools). The class table is
`safeland.labels.agents`; readers of detection ground truth and the detector's training data are in
`safeland.training.datasets.detection` and `safeland.training.detect`. See docs/detection.md.

May import: the base modules, `labels`, `models` and `static`; no later stage of the video chain.
"""

from safeland.labels.agents import CLASSES, SOURCE_CLASSES, class_id
from safeland.dynamic.detect.detector import DEFAULT_DETECTOR, Detector

__all__ = ["CLASSES", "SOURCE_CLASSES", "class_id", "Detector", "DEFAULT_DETECTOR"]
