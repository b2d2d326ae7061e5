"""The `yolo` extra: a user's own ultralytics weights behind `Detector.load("yolo:PATH.pt")`.

ultralytics needs torchvision, so these run in `.venv-smp` (scripts/test_smp.sh sets SAFELAND_REQUIRE_SMP=1,
which turns a missing package into a failure); elsewhere they skip. The model is built from ultralytics' own
YAML architecture file, so nothing is downloaded; YOLO_OFFLINE keeps ultralytics from looking for updates.
"""

from __future__ import annotations

import importlib
import os

import numpy as np
import pytest

os.environ.setdefault("YOLO_OFFLINE", "1")
REQUIRED = os.environ.get("SAFELAND_REQUIRE_SMP") == "1"
ultralytics = importlib.import_module("ultralytics") if REQUIRED else \
    pytest.importorskip("ultralytics", reason="ultralytics is not installed; scripts/test_smp.sh runs these tests")

from safeland.cli import main as cli  # noqa: E402
from safeland.dynamic.detect import CLASSES, Detector  # noqa: E402
from safeland.errors import SafelandError  # noqa: E402

COCO_FIRST = ["person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck"]


@pytest.fixture(scope="module")
def yolo_weights(tmp_path_factory):
    """An untrained YOLO11n built from its YAML file, with COCO's first class names, saved as a .pt file."""
    import torch

    torch.manual_seed(0)
    model = ultralytics.YOLO("yolo11n.yaml")
    model.model.names = {i: (COCO_FIRST[i] if i < len(COCO_FIRST) else f"class{i}") for i in range(80)}
    path = tmp_path_factory.mktemp("yolo") / "yolo11n_untrained.pt"
    model.save(str(path))
    return path


def test_yolo_backend_maps_classes_and_returns_detections(yolo_weights):
    det = Detector.load(f"yolo:{yolo_weights}", conf=0.001)
    # COCO's person, bicycle, car, motorcycle, bus and truck map onto safeland's classes; the rest are dropped
    assert [det._map[i] for i in range(8)] == [0, 1, 2, 1, None, 3, None, 3]
    rgb = np.random.default_rng(0).integers(0, 256, (360, 640, 3), dtype=np.uint8)
    out = det.detect(rgb)
    assert out.xyxy.shape[1] == 4 and out.xyxy.dtype == np.float32
    assert set(out.data["class_name"]) <= set(CLASSES)
    assert set(out.class_id.tolist()) <= {0, 1, 2, 3}
    sliced = det.detect(np.zeros((700, 1300, 3), np.uint8), slice_px=640, overlap=0.1)
    assert set(sliced.data["class_name"]) <= set(CLASSES)


def test_cli_detect_with_yolo_weights(yolo_weights, tmp_path):
    from PIL import Image

    Image.fromarray(np.random.default_rng(1).integers(0, 256, (320, 320, 3), dtype=np.uint8)).save(tmp_path / "a.png")
    assert cli(["detect", str(tmp_path / "a.png"), "--out", str(tmp_path / "out"), "--model", f"yolo:{yolo_weights}",
                "--conf", "0.001", "--no-progress"]) == 0
    assert (tmp_path / "out" / "a_dets.png").is_file() and (tmp_path / "out" / "detections.json").is_file()


def test_missing_yolo_file_is_one_clear_error(tmp_path):
    with pytest.raises(SafelandError, match="no such YOLO weights file"):
        Detector.load(f"yolo:{tmp_path / 'none.pt'}")
