"""safeland.dynamic.detect: readers, targets and decoding, the Detector (whole frame and sliced), COCO evaluation,
ONNX parity, training with `task: detect`, and the `detect` / `detect-eval` commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from safeland.cli import main as cli
from safeland.dynamic.detect import CLASSES, SOURCE_CLASSES, Detector, class_id
from safeland.training.datasets.detection import mask_boxes, read_coco, read_visdrone, read_yolo
from safeland.training.datasets.detection_dataset import DetectionTrainSet, draw_targets
from safeland.dynamic.detect.evaluate import coco_ground_truth, coco_scores
from safeland.training.datasets.detection import DetectionSample, shared_detection_samples
from safeland.errors import SafelandError
from safeland.models import create_model, save_checkpoint
from safeland.models.centernet import decode_peaks

TINY_CENTERNET = dict(encoder="plain", pretrained=False, neck_channels=16, head_channels=16)


def tiny_detector_checkpoint(path: Path) -> Path:
    torch.manual_seed(0)
    save_checkpoint(path, create_model("centernet", **TINY_CENTERNET), config={"data": {"full_frame_px": 256}})
    return path


def write_coco_scene(folder: Path, n: int = 4, size: int = 160) -> Path:
    """n images with bright squares (cars) on a dark ground, and their COCO file."""
    rng = np.random.default_rng(0)
    (folder / "images").mkdir(parents=True)
    images, anns = [], []
    for i in range(1, n + 1):
        img = np.full((size, size, 3), 40, np.uint8)
        for _ in range(3):
            x, y = (int(v) for v in rng.integers(10, size - 40, 2))
            img[y:y + 20, x:x + 30] = 230
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": 3, "bbox": [x, y, 30, 20], "iscrowd": 0})
        Image.fromarray(img).save(folder / "images" / f"f{i:03d}.png")
        images.append({"id": i, "file_name": f"f{i:03d}.png", "width": size, "height": size})
    path = folder / "instances.json"
    path.write_text(json.dumps({"images": images, "annotations": anns,
                                "categories": [{"id": 3, "name": "car"}]}))
    return path


# ------------------------------------------------------------------------------------------------ classes

def test_class_table_maps_onto_the_four_classes():
    assert CLASSES == ("person", "two_wheeler", "vehicle", "large_vehicle")
    assert set(SOURCE_CLASSES.values()) == set(CLASSES)
    assert class_id("Awning-Tricycle") == CLASSES.index("vehicle")
    assert class_id("Pedestrian") == 0 and class_id("Bus") == 3 and class_id("Biker") == 1
    assert class_id("tree") is None


# ------------------------------------------------------------------------------------------------ readers

def test_read_coco_maps_classes_and_keeps_negatives(tmp_path):
    data = {"images": [{"id": 1, "file_name": "a.jpg", "width": 100, "height": 80},
                       {"id": 2, "file_name": "b.jpg", "width": 100, "height": 80}],
            "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [10, 20, 30, 40]},
                            {"id": 2, "image_id": 1, "category_id": 2, "bbox": [0, 0, 5, 5]},
                            {"id": 3, "image_id": 1, "category_id": 1, "bbox": [0, 0, 9, 9], "iscrowd": 1}],
            "categories": [{"id": 1, "name": "truck"}, {"id": 2, "name": "tree"}]}
    (tmp_path / "gt.json").write_text(json.dumps(data))
    a, b = read_coco(tmp_path / "gt.json")
    np.testing.assert_allclose(a.boxes, [[10, 20, 40, 60]])
    assert a.class_ids.tolist() == [CLASSES.index("large_vehicle")] and a.dropped == {"tree": 1}
    assert len(b.boxes) == 0 and b.image_path == tmp_path / "b.jpg"
    data["annotations"].append({"id": 4, "image_id": 9, "category_id": 1, "bbox": [0, 0, 1, 1]})
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(SafelandError, match="image_id 9"):
        read_coco(tmp_path / "bad.json")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(SafelandError, match="junk.json: not valid JSON"):
        read_coco(tmp_path / "junk.json")


def test_read_yolo_and_visdrone_folders(tmp_path):
    y = tmp_path / "yolo"
    (y / "images").mkdir(parents=True)
    (y / "labels").mkdir()
    Image.new("RGB", (200, 100)).save(y / "images" / "x.jpg")
    Image.new("RGB", (200, 100)).save(y / "images" / "neg.jpg")
    (y / "labels" / "x.txt").write_text("1 0.5 0.5 0.2 0.4\n0 0.1 0.1 0.1 0.1\n")
    (y / "data.yaml").write_text("names: [tree, pedestrian]\n")
    x, neg = sorted(read_yolo(y), key=lambda s: s.id != "x")
    np.testing.assert_allclose(x.boxes, [[80, 30, 120, 70]], atol=1e-4)
    assert x.class_ids.tolist() == [0] and x.dropped == {"tree": 1} and len(neg.boxes) == 0
    (y / "labels" / "x.txt").write_text("1 0.5 oops\n")
    with pytest.raises(SafelandError, match=r"x.txt:1: expected 'class cx cy w h'"):
        read_yolo(y)

    v = tmp_path / "visdrone"
    (v / "images").mkdir(parents=True)
    (v / "annotations").mkdir()
    Image.new("RGB", (64, 64)).save(v / "images" / "0001.jpg")
    (v / "annotations" / "0001.txt").write_text("1,2,10,20,1,1,0,0\n5,5,10,10,0,4,0,0\n3,3,6,6,1,10,0,0\n"
                                                "0,0,4,4,1,11,0,0\n")
    (s,) = read_visdrone(v)
    np.testing.assert_allclose(s.boxes, [[1, 2, 11, 22], [3, 3, 9, 9]])
    assert s.class_ids.tolist() == [0, CLASSES.index("two_wheeler")]  # ignored region and "others" dropped
    assert s.dropped == {"car": 1, "others": 1}


def test_mask_boxes_one_box_per_region():
    mask = np.zeros((50, 60), np.uint8)
    mask[5:15, 5:10] = 1  # a person
    mask[30:40, 20:45] = 3  # a car
    mask[45:47, 0:2] = 1  # 4 px of label noise: dropped
    boxes, cids = mask_boxes(mask)
    order = np.argsort(cids)
    np.testing.assert_array_equal(boxes[order], [[5, 5, 10, 15], [20, 30, 45, 40]])
    assert cids[order].tolist() == [0, 2]


def test_shared_sets_split_by_group(shared_data):
    roots = {"semantic_drone": shared_data / "semantic_drone", "cats_cars": shared_data / "detection/cats_cars",
             "sar_beaches": shared_data / "detection/sar_beaches", "aeroscapes": shared_data / "aeroscapes"}
    for name, root in roots.items():
        if not root.is_dir():
            pytest.skip(f"{root} missing")
        groups = {split: {s.group for s in shared_detection_samples(name, root, split)} for split in ("train", "val", "test")}
        assert all(groups.values()), name
        assert not (groups["train"] & groups["val"]) and not (groups["train"] & groups["test"]), name
        assert not (groups["val"] & groups["test"]), name


# ----------------------------------------------------------------------------------- targets and decoding

def test_targets_decode_back_to_the_boxes():
    boxes = np.array([[10, 12, 50, 40], [100.5, 60.25, 112.5, 90.75]], np.float32)
    t = draw_targets(boxes, np.array([0, 2]), (128, 160), n_classes=4)
    assert t["heat"].max() == 1.0 and t["mask"].sum() == 2
    peak = np.zeros_like(t["heat"])
    size = np.zeros((2,) + t["heat"].shape[1:], np.float32)
    offset = np.zeros_like(size)
    w = t["heat"].shape[2]
    for k in range(2):
        c = [0, 2][k]
        iy, ix = divmod(int(t["index"][k]), w)
        peak[c, iy, ix] = 0.9
        size[:, iy, ix], offset[:, iy, ix] = t["size"][k], t["offset"][k]
    got, scores, cids = decode_peaks(torch.from_numpy(peak), torch.from_numpy(size), torch.from_numpy(offset), conf=0.5)
    order = np.argsort(cids.numpy())
    np.testing.assert_allclose(got.numpy()[order], boxes, atol=1e-3)
    assert cids.numpy()[order].tolist() == [0, 2]


def test_training_crops_keep_boxes_inside_and_targets_consistent(tmp_path):
    samples = read_coco(write_coco_scene(tmp_path))
    ds = DetectionTrainSet(samples, 4, crop_px=96, full_frame_px=128, seed=3)
    for i in range(len(ds)):
        item = ds[i]
        assert item["image"].shape == (3, 96, 96) and item["heat"].shape == (4, 24, 24)
        n = int(item["mask"].sum())
        assert n == int((item["heat"] == 1).sum())  # one exact peak per kept object
        assert torch.all(item["size"][:n] > 0)  # log(box side / 4) of >= 8 px boxes


# ----------------------------------------------------------------------------------------------- detector

class BlobRunner:
    """A stand-in network: a peak at the centre of every bright 4x4-or-larger blob in the input it is given."""

    def __call__(self, image):
        import cv2

        gray = (image[0].mean(0) > 0.5).astype(np.uint8)
        h4, w4 = image.shape[2] // 4, image.shape[3] // 4
        peaks, size, offset = np.zeros((4, h4, w4), np.float32), np.zeros((2, h4, w4), np.float32), \
            np.zeros((2, h4, w4), np.float32)
        n, _, stats, _ = cv2.connectedComponentsWithStats(gray)
        for x, y, w, h, _area in stats[1:]:
            if w >= 4 and h >= 4:
                cx, cy = (x + w / 2) / 4, (y + h / 2) / 4
                ix, iy = int(cx), int(cy)
                peaks[0, iy, ix] = 0.9
                size[:, iy, ix] = np.log([w / 4, h / 4])
                offset[:, iy, ix] = cx - ix, cy - iy
        return peaks, size, offset


def test_slicing_finds_small_objects_the_whole_frame_misses(monkeypatch):
    import supervision as sv

    rgb = np.zeros((1200, 1600, 3), np.uint8)
    rgb[700:708, 300:308] = 255  # 8 px: 3 px once the frame is shrunk to 640, 8 px in a native slice
    rgb[100:300, 900:1200] = 255  # large: whole in the frame pass, cut by slices
    det = Detector(BlobRunner(), input_px=640)
    whole = det.detect(rgb)
    assert len(whole) == 1 and whole.xyxy[0][0] == pytest.approx(900, abs=3)
    calls = []
    original = sv.InferenceSlicer.__call__
    monkeypatch.setattr(sv.InferenceSlicer, "__call__", lambda self, img: calls.append(1) or original(self, img))
    sliced = det.detect(rgb, slice_px=400, overlap=0.25)
    assert calls, "slicing must go through supervision's InferenceSlicer"
    small = [b for b in sliced.xyxy if b[2] - b[0] < 20]
    assert len(small) == 1
    np.testing.assert_allclose(small[0], [300, 700, 308, 708], atol=0.5)
    assert any(b[2] - b[0] > 250 for b in sliced.xyxy)  # the large object kept whole by the frame pass
    assert list(sliced.data["class_name"]) == ["person"] * len(sliced)


def test_detector_any_image_size_and_errors(tmp_path):
    det = Detector.load(tiny_detector_checkpoint(tmp_path / "d.pt"), conf=0.01)
    assert det.input_px == 256
    out = det.detect(np.zeros((77, 101, 3), np.uint8))
    assert out.xyxy.dtype == np.float32 and (out.xyxy[:, 2] <= 101).all() and (out.xyxy[:, 3] <= 77).all()
    assert len(out.data["class_name"]) == len(out)
    with pytest.raises(SafelandError, match="uint8"):
        det.detect(np.zeros((64, 64, 3), np.float32))
    with pytest.raises(SafelandError, match="slice_px"):
        det.detect(np.zeros((64, 64, 3), np.uint8), slice_px=10)
    with pytest.raises(SafelandError, match="conf"):
        det.detect(np.zeros((64, 64, 3), np.uint8), conf=0)
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "s.pt", create_model("or-slznet", rgb_encoder="plain", pretrained=False))
    with pytest.raises(SafelandError, match="not a detector"):
        Detector.load(tmp_path / "s.pt")


def test_onnx_backend_matches_torch(tmp_path):
    pytest.importorskip("onnxruntime")
    from safeland.dynamic.detect.export import export_detector_onnx

    ckpt = tiny_detector_checkpoint(tmp_path / "d.pt")
    rgb = np.random.default_rng(0).integers(0, 256, (150, 170, 3), dtype=np.uint8)  # no flat areas: no ties
    runs = []
    for backend in ("torch", "onnx"):
        d = Detector.load(ckpt, backend=backend, conf=0.02)
        d.max_det = 100000  # every peak: an untrained model's near-ties must not decide which boxes make the cut
        runs.append(d.detect(rgb))
    a, b = runs
    assert len(a) > 50 and abs(len(a) - len(b)) <= 0.02 * len(a)
    gap = np.abs(a.xyxy[:, None, :] - b.xyxy[None, :, :]).max(-1).min(1)  # nearest ONNX box of each torch box
    assert (gap < 1e-2).mean() >= 0.98
    from safeland.models import load_model

    report = export_detector_onnx(load_model(ckpt), tmp_path / "d.onnx", input_px=256)
    assert report["ok"] and (tmp_path / "d.onnx").is_file()
    c = Detector.load(tmp_path / "d.onnx", conf=0.02)
    c.max_det = 100000
    assert c.input_px == 256 and len(c.detect(rgb)) == len(b)


# --------------------------------------------------------------------------------------------- evaluation

def test_coco_scores_from_pycocotools():
    samples = [DetectionSample(Path(f"{i}.jpg"), np.array([[10, 10, 50, 50], [60, 60, 90, 95]], np.float32),
                               np.array([0, 2]), width=100, height=100) for i in range(4)]
    gt = coco_ground_truth(samples)
    perfect = [{"image_id": a["image_id"], "category_id": a["category_id"], "bbox": a["bbox"], "score": 0.9}
               for a in gt["annotations"]]
    m = coco_scores(gt, perfect)
    assert m["map50"] == pytest.approx(1.0) and set(m["per_class"]) == {"person", "vehicle"}  # absent classes out
    half = [r for r in perfect if r["category_id"] == 1 or r["image_id"] <= 2]
    m = coco_scores(gt, half)
    assert m["per_class"]["vehicle"]["recall50"] == pytest.approx(0.5)
    assert m["per_class"]["person"]["ap50"] == pytest.approx(1.0)


# ------------------------------------------------------------------------------------------------ training

def test_train_task_detect_resumes_and_gives_a_detector(tmp_path):
    from safeland.training.config import load_config
    from safeland.training.train import train

    gt = write_coco_scene(tmp_path / "data", n=6)
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(json.dumps({
        "task": "detect", "out_dir": str(tmp_path / "run"),
        "model": {"name": "centernet", "kwargs": TINY_CENTERNET},
        "data": {"full_frame_px": 160, "crop_px": 96,
                 "train": [{"set": "coco", "json": str(gt)}], "val": [{"set": "coco", "json": str(gt)}]},
        "train": {"epochs": 2, "batch_size": 2, "steps_per_epoch": 3, "monitor": "map50", "ckpt_every_steps": 1,
                  "lr": 1e-3}}))
    cfg = load_config(cfg_path)
    stopped = train(cfg, stop_after_steps=4, quiet=True)
    assert stopped["stopped"] and stopped["steps"] == 4
    done = train(cfg, resume=True, quiet=True)
    assert done["steps"] == 6 and done["epochs_done"] == 2  # the second epoch resumed at its second step
    val = json.loads((tmp_path / "run" / "log.jsonl").read_text().splitlines()[-1])["val"]
    assert set(val) >= {"map50", "map50_95", "sets"} and 0.0 <= val["map50"] <= 1.0
    det = Detector.load(tmp_path / "run" / "best.pt")
    assert det.input_px == 160  # the config's full_frame_px
    bad = dict(json.loads(cfg_path.read_text()), task="safety")
    cfg_path.write_text(json.dumps(bad))
    with pytest.raises(SafelandError, match="does not fit model"):
        train(load_config(cfg_path), quiet=True, overwrite=True)


# ------------------------------------------------------------------------------------------------- the CLI

def test_cli_detect_folder_writes_overlays_coco_and_mot(tmp_path, capsys):
    from safeland.dynamic.track import read_mot

    ckpt = tiny_detector_checkpoint(tmp_path / "d.pt")
    frames = write_coco_scene(tmp_path / "seq", n=3).parent / "images"
    out = tmp_path / "out"
    assert cli(["detect", str(frames), "--out", str(out), "--model", str(ckpt), "--conf", "0.01",
                "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["det.txt", "detections.json", "f001_dets.png", "f002_dets.png",
                                                    "f003_dets.png"]
    results = json.loads((out / "detections.json").read_text())
    assert results and {"image_id", "category_id", "bbox", "score", "file_name"} <= set(results[0])
    dets = read_mot(out / "det.txt", kind="det")
    assert len(dets) == len(results) and set(np.unique(dets.frame)) <= {1, 2, 3}
    assert cli(["track", "--dets", str(out / "det.txt"), "--images", str(frames), "--out", str(tmp_path / "t.txt"),
                "--no-progress"]) == 0
    # a second run refuses to overwrite; bad options and bad images fail before anything is written
    assert cli(["detect", str(frames), "--out", str(out), "--model", str(ckpt), "--no-progress"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert cli(["detect", str(frames), "--out", str(tmp_path / "o2"), "--model", str(ckpt), "--conf", "0"]) == 2
    assert "--conf" in capsys.readouterr().err
    (tmp_path / "broken.jpg").write_bytes(b"not an image")
    assert cli(["detect", str(frames / "f001.png"), str(tmp_path / "broken.jpg"), "--out", str(tmp_path / "o3"),
                "--model", str(ckpt)]) == 2
    err = capsys.readouterr().err
    assert "broken.jpg" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o2").exists() and not (tmp_path / "o3").exists()


def test_cli_detect_eval_json(tmp_path, capsys):
    ckpt = tiny_detector_checkpoint(tmp_path / "d.pt")
    gt = write_coco_scene(tmp_path / "data", n=2)
    assert cli(["detect-eval", "--model", str(ckpt), "--coco", str(gt), "--json", str(tmp_path / "m.json"),
                "--slice", "96", "--overlap", "0.25", "--no-progress"]) == 0
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["n_images"] == 2 and set(m["ap50"]) == {"vehicle"} and set(m["recall50"]) == {"vehicle"}
    assert 0 <= m["map50"] <= 1 and 0 <= m["map50_95"] <= m["map50"] + 1e-9 and m["slice_px"] == 96
    assert "vehicle" in capsys.readouterr().out
    assert cli(["detect-eval", "--model", str(ckpt), "--coco", str(tmp_path / "none.json")]) == 2
    assert "none.json" in capsys.readouterr().err


def test_cli_export_writes_a_detector_graph(tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    ckpt = tiny_detector_checkpoint(tmp_path / "d.pt")
    assert cli(["export", "--model", str(ckpt), "--onnx", str(tmp_path / "d.onnx")]) == 0
    assert "peak mismatches" in capsys.readouterr().out
    det = Detector.load(tmp_path / "d.onnx")
    assert det.input_px == 256 and det.classes == CLASSES


# ------------------------------------------------------------------------------------------ the shipped model

def test_shipped_detector_is_small_half_precision_and_loads():
    from safeland.dynamic.detect import DEFAULT_DETECTOR
    from safeland.models import read_checkpoint

    assert DEFAULT_DETECTOR.is_file() and DEFAULT_DETECTOR.stat().st_size <= 10e6
    ckpt = read_checkpoint(DEFAULT_DETECTOR)
    assert ckpt["dtype"] == "float16" and ckpt["spec"]["name"] == "centernet"
    det = Detector.load("default")
    assert det.classes == CLASSES and det.input_px == 640


def test_shipped_detector_finds_cars_and_people_on_validation_images(shared_data):
    """Real data, val splits only (the test splits are for the documented figures): the shipped model must
    keep finding what it found when it was chosen (docs/detection.md gives the full-split figures)."""
    from safeland.dynamic.detect.evaluate import EVAL_CONF, evaluate_detector

    det = Detector.load("default", conf=EVAL_CONF)
    cars = shared_detection_samples("cats_cars", shared_data / "detection/cats_cars", "val")[:24]
    assert evaluate_detector(det, cars)["per_class"]["vehicle"]["ap50"] >= 0.85
    people = shared_detection_samples("semantic_drone", shared_data / "semantic_drone", "val")
    assert evaluate_detector(det, people, slice_px=640)["per_class"]["person"]["recall50"] >= 0.5


def test_onnx_detector_export_is_cached(tmp_path, monkeypatch):
    pytest.importorskip("onnxruntime")
    from safeland.models import onnx as export

    monkeypatch.setenv("SAFELAND_CACHE_DIR", str(tmp_path / "cache"))
    ckpt = tiny_detector_checkpoint(tmp_path / "d.pt")
    first = Detector.load(ckpt, backend="onnx")
    assert len(list((tmp_path / "cache" / "onnx").glob("*.onnx"))) == 1
    monkeypatch.setattr("safeland.dynamic.detect.export.detector_onnx_bytes",
                        lambda *a, **k: pytest.fail("a cache hit must not export again"))
    second = Detector.load(ckpt, backend="onnx")
    assert second.input_px == first.input_px == 256 and second.classes == CLASSES
    assert export.cache_dir() == tmp_path / "cache"
