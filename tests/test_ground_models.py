"""The models at their working ground resolution: `Predictor.predict(..., gsd_m=)` and `Detector.detect(...,
gsd_m=)` resample the input so that the ground appears at the resolution the model records, and say when a photo is
coarser than the model resolves."""

import numpy as np
import pytest

from safeland.dynamic.detect import Detector
from safeland.errors import SafelandError
from safeland.ground import ModelGround
from safeland.static.predictor import Predictor

GROUND = ModelGround(working_m=0.04, train_m=(0.03, 0.05), resolves_m=0.06)


def _size_runner(seen):
    def run(image, dfi=None):
        seen.append(image.shape[2:])
        h, w = image.shape[2:]
        return np.full((h, w), 0.9, np.float32), np.full((h, w), 4, np.uint8), np.ones((h, w), np.float32)
    return run


def test_the_photo_is_resampled_to_the_working_ground_resolution():
    seen = []
    pred = Predictor(_size_runner(seen), resize_short_px=64, tile_px=4096, ground=GROUND)
    rgb = np.zeros((400, 600, 3), np.uint8)
    pred.predict(rgb)  # no ground resolution: the short-side rule (64 px)
    pred.predict(rgb, gsd_m=0.01)  # 1 cm/px for a 4 cm/px model: a quarter of the pixels each way
    pred.predict(rgb, gsd_m=0.05)  # coarser than working: enlarged 1.25x
    pred.predict(rgb, gsd_m=0.20)  # far coarser: enlarged only to the 6 cm/px it resolves (1.5x)
    assert seen == [(64, 96), (128, 160), (512, 768), (608, 928)]  # padded to multiples of 32
    assert pred.input_gsd_m is None  # the predictor itself is unchanged


def test_maps_lose_confidence_and_landing_is_refused_on_ground_too_coarse_to_resolve():
    pred = Predictor(_size_runner([]), resize_short_px=64, ground=GROUND)
    rgb = np.zeros((200, 300, 3), np.uint8)
    assert pred.predict(rgb, gsd_m=0.05).confidence.min() == pytest.approx(1.0)
    coarse = pred.predict(rgb, gsd_m=0.12)
    assert coarse.confidence.max() == pytest.approx(0.5)  # 0.06 / 0.12
    assert pred.ground_refusal(0.05) is None and pred.ground_refusal(None) is None
    assert pred.ground_refusal(0.12) == ("ground resolution 0.120 m/px is coarser than the 0.060 m/px this model "
                                         "resolves: fly lower or give a finer image")
    for method in ("predict_cautious", "predict_zooms", "predict_views"):
        maps = getattr(pred, method)(rgb, gsd_m=0.12)
        for m in maps if isinstance(maps, list) else [maps]:
            assert m.confidence.max() == pytest.approx(0.5), method
    first, checked = pred.predict_checked(rgb, gsd_m=0.12, views=())
    assert first.confidence.max() == pytest.approx(0.5) and checked.confidence.max() <= 0.5 + 1e-6


def test_a_model_without_a_ground_record_keeps_its_short_side_rule():
    seen = []
    pred = Predictor(_size_runner(seen), resize_short_px=64, tile_px=4096)
    pred.predict(np.zeros((400, 600, 3), np.uint8), gsd_m=0.01)
    assert seen == [(64, 96)] and pred.ground_refusal(1.0) is None
    with pytest.raises(SafelandError, match="gsd_m must be a positive number of metres per pixel"):
        pred.predict(np.zeros((40, 60, 3), np.uint8), gsd_m=0)


def test_the_shipped_models_record_their_ground_resolutions():
    pred, det = Predictor.load("default"), Detector.load("default")
    for g in (pred.ground, det.ground):
        assert g is not None and g.train_m[0] <= g.working_m <= g.train_m[1] and g.resolves_m >= g.working_m


class _BlobRunner:
    """A stand-in CenterNet: a peak at the centre of every bright blob of 6 to 14 input pixels (the 'learnt size')."""

    def __call__(self, image):
        import cv2

        gray = (image[0].mean(0) > 0.5).astype(np.uint8)
        h4, w4 = image.shape[2] // 4, image.shape[3] // 4
        peaks, size, offset = (np.zeros((4, h4, w4), np.float32), np.zeros((2, h4, w4), np.float32),
                               np.zeros((2, h4, w4), np.float32))
        for x, y, w, h, _ in cv2.connectedComponentsWithStats(gray)[2][1:]:
            if 6 <= w <= 14 and 6 <= h <= 14:
                cx, cy = (x + w / 2) / 4, (y + h / 2) / 4
                peaks[0, int(cy), int(cx)] = 0.9
                size[:, int(cy), int(cx)] = np.log([w / 4, h / 4])
                offset[:, int(cy), int(cx)] = cx - int(cx), cy - int(cy)
        return peaks, size, offset


def test_the_detector_finds_objects_at_their_physical_size_whatever_the_altitude():
    # a 0.4 m object on a 1 cm/px frame is 40 px: outside the stand-in's learnt 6-14 px, whole or sliced; at the
    # working 4 cm/px it is 10 px
    rgb = np.zeros((800, 1200, 3), np.uint8)
    rgb[300:340, 500:540] = 255
    det = Detector(_BlobRunner(), input_px=640, ground=GROUND)
    assert len(det.detect(rgb)) == 0 and len(det.detect(rgb, slice_px=640)) == 0
    found = det.detect(rgb, gsd_m=0.01)
    assert len(found) == 1
    np.testing.assert_allclose(found.xyxy[0], [500, 300, 540, 340], atol=4)
    assert found.data["class_name"][0] == "person"



def test_landing_gives_the_spec_ground_resolution_to_the_model_and_refuses_what_it_cannot_resolve():
    from safeland.landing import LandingSpec, landing_map_predictor

    seen = []
    pred = Predictor(_size_runner(seen), resize_short_px=64, tile_px=4096, ground=GROUND)
    rgb = np.zeros((400, 600, 3), np.uint8)
    for zooms, tiles in (((1.0,), "sites"), ((1.0, 2.0), "sites"), ((1.0, 2.0), "all")):
        fine = landing_map_predictor(pred, zooms, LandingSpec(gsd_m=0.05, footprint_m=1.0, margin_m=0.2), tiles)
        _, _, sel = fine(rgb)
        assert seen[0] == (512, 768) and (sel is None or sel.refusal is None)  # 0.05 / 0.04: enlarged 1.25x
        seen.clear()
        coarse = landing_map_predictor(pred, zooms, LandingSpec(gsd_m=0.12, footprint_m=3.0, margin_m=0.5), tiles)
        _, landing_map, sel = coarse(rgb)
        assert sel.sites == [] and sel.refusal.startswith("ground resolution 0.120 m/px is coarser than the 0.060")
        assert landing_map.confidence.max() == pytest.approx(0.5)
        seen.clear()


def test_auto_slicing_looks_at_native_slices_of_frames_longer_than_three_input_sizes():
    det = Detector(_BlobRunner(), input_px=640)
    big, medium = np.zeros((1600, 2400, 3), np.uint8), np.zeros((1200, 1800, 3), np.uint8)
    big[700:710, 1000:1010] = medium[500:510, 800:810] = 255  # 10 px: 2-4 px once shrunk to 640
    assert len(det.detect(big, slice_px="auto")) == 1 and len(det.detect(big)) == 0
    assert len(det.detect(medium, slice_px="auto")) == 0  # 1800 px <= 3 x 640: the whole frame only


def test_detect_cli_takes_the_ground_resolution(tmp_path, monkeypatch):
    from PIL import Image

    from safeland.cli import main

    frame = np.zeros((800, 1200, 3), np.uint8)
    frame[300:340, 500:540] = 255
    Image.fromarray(frame).save(tmp_path / "f.png")
    monkeypatch.setattr(Detector, "load", classmethod(lambda cls, *a, **k: Detector(_BlobRunner(), input_px=640,
                                                                                    ground=GROUND)))
    import json

    assert main(["detect", str(tmp_path / "f.png"), "--out", str(tmp_path / "a"), "--no-progress"]) == 0
    assert json.loads((tmp_path / "a" / "detections.json").read_text()) == []
    assert main(["detect", str(tmp_path / "f.png"), "--out", str(tmp_path / "b"), "--gsd-m", "0.01",
                 "--no-progress"]) == 0
    assert len(json.loads((tmp_path / "b" / "detections.json").read_text())) == 1


def test_map_maps_at_the_working_ground_resolution_when_given_one(tmp_path, monkeypatch):
    """`safeland map --gsd-m` (no --sites): the network sees the photo resized to the model's working resolution."""
    import torch
    from PIL import Image

    from safeland.cli import main
    from safeland.static import predictor as predictor_module
    from tiny import write_tiny_checkpoint

    ckpt = write_tiny_checkpoint(tmp_path / "tiny.pt", resize_short_px=64)
    state = torch.load(ckpt, weights_only=True)
    state["extra"] = {"ground": GROUND.record()}
    torch.save(state, ckpt)
    Image.fromarray(np.zeros((200, 300, 3), np.uint8)).save(tmp_path / "p.png")
    seen = []
    real = predictor_module.Predictor._run_one

    def spy(self, x, d):
        seen.append(x.shape[1:])
        return real(self, x, d)

    monkeypatch.setattr(predictor_module.Predictor, "_run_one", spy)
    assert main(["map", str(tmp_path / "p.png"), "--model", str(ckpt), "--out", str(tmp_path / "a")]) == 0
    assert main(["map", str(tmp_path / "p.png"), "--model", str(ckpt), "--out", str(tmp_path / "b"),
                 "--gsd-m", "0.02"]) == 0
    assert seen == [(64, 96), (100, 150)]  # the short-side rule, then 0.02 / 0.04 of the photo
