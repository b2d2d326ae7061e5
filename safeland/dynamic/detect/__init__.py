"""People and vehicles in aerial images (thesis Ch. 5.2.1): the first link of the dynamic pipeline.

    from safeland.detect import Detector
    detector = Detector.load("default")                   # the shipped CenterNet (EfficientNet-Lite0)
    dets = detector.detect(rgb, slice_px=640)             # supervision.Detections: xyxy, confidence, class_id
    dets.data["class_name"]                               # "person", "two_wheeler", "vehicle", "large_vehicle"

Readers of detection ground truth (`readers`), the class table (`classes`), COCO evaluation (`evaluate`),
training data (`dataset`, `training`) and ONNX export (`export`). See docs/detection.md.
"""

from safeland.detect.classes import CLASSES, SOURCE_CLASSES, class_id
from safeland.detect.detector import DEFAULT_DETECTOR, Detector
from safeland.detect.readers import (DetectionSample, mask_boxes, read_aeroscapes_boxes, read_coco, read_visdrone,
                                     read_yolo, shared_detection_samples)

__all__ = ["CLASSES", "SOURCE_CLASSES", "class_id", "Detector", "DEFAULT_DETECTOR", "DetectionSample", "read_coco",
           "read_yolo", "read_visdrone", "mask_boxes", "read_aeroscapes_boxes", "shared_detection_samples"]
