"""Forecasting by agent class (safeland.dynamic.forecast.classes): each track gets its class's forecaster, an unknown
class the default; per-class checkpoints round trip; fine-tuning from one member of an ensemble; the live
forecaster, VideoSafety and `safeland dynamic` / `safeland video` dispatch by the detector's class."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from safeland.errors import SafelandError
from safeland.dynamic.forecast.classes import (SHIPPED_CLASS_WEIGHTS, ClassForecaster, detector_class, load_class_forecaster,
                                       parse_class_forecasters)
from safeland.dynamic.forecast.live import LiveForecaster
from safeland.dynamic.forecast.predictors import Forecast
from safeland.models.seq2seq import build_model
from safeland.dynamic.forecast.seq2seq import DEFAULT_WEIGHTS, load_predictor
from safeland.models import read_checkpoint, save_checkpoint
from test_dynamic import _run, flight  # noqa: F401  (the simulated flight and its tracks, for safeland dynamic)


class _Tagged:
    """A stand-in seq2seq forecaster whose forecasts are the last position + `tag` metres in x (so the rows say who
    forecast them), sigma = tag."""

    name, obs_len, pred_len, neighbours, neighbour_history = "seq2seq", 8, 12, 0, 1

    def __init__(self, tag: float):
        self.tag, self.info, self.calls = float(tag), {"path": f"tag{tag}"}, []

    def predict(self, obs, gsd_m=1.0, pred_len=None, neighbours=None):
        obs = np.asarray(obs, np.float64)
        self.calls.append(len(obs))
        s = np.broadcast_to(np.asarray(gsd_m, np.float64), (len(obs),))
        mean = np.repeat(obs[:, -1:], 12, axis=1)
        mean[..., 0] += self.tag / s[:, None]
        return Forecast(mean=mean, sigma=np.full(12, self.tag))


def _obs(n: int) -> np.ndarray:
    return np.cumsum(np.ones((n, 8, 2)), axis=1) + np.arange(n)[:, None, None] * 10.0


def test_each_track_gets_the_forecaster_of_its_class_and_unknown_classes_the_default():
    default, biker, car = _Tagged(1.0), _Tagged(2.0), _Tagged(3.0)
    cf = ClassForecaster(default, {"two_wheeler": biker, "vehicle": car})
    obs = _obs(6)
    classes = ["person", "two_wheeler", "Biker", "vehicle", "dragon", "large_vehicle"]  # Biker: an SDD label
    fc = cf.predict(obs, gsd_m=0.5, classes=classes)
    shift = (fc.mean[:, 0, 0] - obs[:, -1, 0]) * 0.5  # metres
    np.testing.assert_allclose(shift, [1, 2, 2, 3, 1, 1])
    np.testing.assert_allclose(fc.sigma[:, 0], [1, 2, 2, 3, 1, 1])
    assert (default.calls, biker.calls, car.calls) == ([3], [2], [1])  # one call per forecaster
    np.testing.assert_allclose(cf.predict(obs).mean[:, 0, 0] - obs[:, -1, 0], 1.0)  # no classes: all default
    assert cf.forecaster_for("Skater") is biker and cf.forecaster_for("Cart") is car and cf.forecaster_for(None) is default
    assert detector_class("Bus") == "large_vehicle" and detector_class("person") == "person"
    with pytest.raises(SafelandError, match="2 class names for 6 tracks"):
        cf.predict(obs, classes=["person", "person"])
    with pytest.raises(SafelandError, match="not a detector class"):
        ClassForecaster(default, {"bicycle": biker})


def test_live_forecaster_passes_each_tracks_class():
    cf = ClassForecaster(_Tagged(1.0), {"two_wheeler": _Tagged(2.0)})
    live = LiveForecaster(cf, memory=None, gsd_m=1.0)
    xy = np.array([[0.0, 0.0], [50.0, 0.0]])
    fc = live.update(0, [4, 7], xy, classes=["two_wheeler", "person"])
    np.testing.assert_allclose(fc.mean[:, 0, 0] - xy[:, 0], [2.0, 1.0])
    with pytest.raises(SafelandError, match="2 tracks but 1 class names"):
        live.update(1, [4, 7], xy, classes=["person"])


def _class_checkpoint(path: Path, push_m: float = 0.5) -> Path:
    """A small single-track forecaster that accelerates along +x (head bias): clearly not the default's forecast."""
    torch.manual_seed(0)
    net = build_model({"hidden": 8, "embed": 4})
    with torch.no_grad():
        net.head.bias[:] = torch.tensor([push_m, 0.0])
    save_checkpoint(path, net, config={"task": "forecast", "data": {"sdd": {"labels": ["Biker", "Skater"]}}},
                    extra={"obs_len": 8, "pred_len": 12, "fps": 2.5, "units": "metres", "sigma_m": [0.1] * 12})
    return path


def test_class_checkpoint_round_trip_and_the_shipped_forecaster_by_class(tmp_path):
    path = _class_checkpoint(tmp_path / "bike.pt")
    cf = load_class_forecaster(by_class={"two_wheeler": str(path)})
    obs = _obs(3) * 0.2
    fc = cf.predict(obs, gsd_m=1.0, classes=["person", "two_wheeler", "vehicle"])
    alone = load_predictor(path).predict(obs[1:2])
    np.testing.assert_allclose(fc.mean[1], alone.mean[0], atol=1e-6)
    np.testing.assert_allclose(fc.sigma[1], alone.sigma, atol=1e-9)
    default = load_predictor(None).predict(obs[[0, 2]], neighbours=None)
    np.testing.assert_allclose(fc.mean[[0, 2]], default.mean, atol=1e-5)  # tracks alone (no neighbours given)
    assert np.abs(fc.mean[1] - load_predictor(None).predict(obs[1:2]).mean[0]).max() > 1.0
    # the shipped forecaster by class: the two-wheeler network, small, trained on SDD bikers and skaters only
    shipped = SHIPPED_CLASS_WEIGHTS["two_wheeler"]
    assert shipped.is_file() and shipped.stat().st_size < 2_000_000
    ck = read_checkpoint(shipped)
    assert ck["spec"]["name"] == "seq2seq-forecast" and ck["config"]["data"]["sdd"]["labels"] == ["Biker", "Skater"]
    assert "eth_ucy" not in ck["config"]["data"]
    sh = load_class_forecaster()
    assert set(sh.by_class) == {"two_wheeler"} and sh.default.info["path"] == str(DEFAULT_WEIGHTS)
    # a class set back to the default, and bad class arguments
    assert load_class_forecaster(by_class={"two_wheeler": None}).by_class == {}
    assert parse_class_forecasters(["Biker=default", f"vehicle={path}"]) == {"two_wheeler": None, "vehicle": str(path)}
    for bad, msg in (("two_wheeler", "CLASS=CHECKPOINT"), ("bicycle=x.pt", "not a detector class"),
                     (f"vehicle={tmp_path / 'nope.pt'}", "is not a file")):
        with pytest.raises(SafelandError, match=msg):
            parse_class_forecasters([bad])


def test_fine_tuning_starts_from_one_member_of_an_ensemble():
    from safeland.dynamic.forecast.seq2seq import model_config
    from safeland.training.forecast import init_weights

    ck = read_checkpoint(DEFAULT_WEIGHTS)
    cfg = model_config(ck)
    net = build_model(cfg)
    init_weights(net, "shipped", cfg, member=1)
    for k, v in net.state_dict().items():
        assert torch.equal(v, ck["state_dict"][f"members.1.{k}"].float())
    with pytest.raises(SafelandError, match="set train.init_member"):
        init_weights(build_model(cfg), "shipped", cfg)
    with pytest.raises(SafelandError, match=r"0\.\.2"):
        init_weights(build_model(cfg), "shipped", cfg, member=3)


def test_video_safety_forecasts_each_agent_with_its_class_forecaster():
    import supervision as sv

    from safeland.dynamic.video import VideoSafety

    cf = ClassForecaster(_Tagged(1.0), {"two_wheeler": _Tagged(4.0)})
    vs = VideoSafety(0.05, 2.5, detector=None, predictor=None, forecaster=LiveForecaster(cf, memory=None, gsd_m=0.05),
                     static_camera=True, choose_site=False)
    frame = np.zeros((120, 200, 3), np.uint8)
    boxes = np.array([[20, 20, 30, 30], [120, 60, 130, 70]], np.float32)
    for k in range(4):
        det = sv.Detections(xyxy=boxes, confidence=np.ones(2, np.float32), class_id=np.array([0, 1]))
        det.data["class_name"] = np.array(["person", "two_wheeler"], dtype=object)
        res = vs.update(frame, detections=det)
    fc = res.forecasts
    assert len(fc.ids) == 2
    by_name = dict(zip(fc.class_names, fc.mean_px[:, 0, 0] - fc.positions_px[:, 0]))
    assert by_name["person"] == pytest.approx(1.0 / 0.05) and by_name["two_wheeler"] == pytest.approx(4.0 / 0.05)
    with pytest.raises(SafelandError, match="go with forecaster='seq2seq'"):
        VideoSafety(0.05, 2.5, detector=None, predictor=None, forecaster="current",
                    class_forecasters={"two_wheeler": None})


def test_safeland_dynamic_forecasts_its_tracks_with_their_class_forecaster(flight, tmp_path):  # noqa: F811 (fixture)

    ckpt = str(_class_checkpoint(tmp_path / "bike.pt", push_m=0.3))
    runs = {}
    for name, extra in (("default", ()), ("bike", ("--agent-class", "two_wheeler", "--class-forecaster",
                                                    f"two_wheeler={ckpt}")),
                        ("person", ("--class-forecaster", f"two_wheeler={ckpt}"))):
        assert _run(flight, tmp_path / name, "--every", "15", *extra) == 0
        runs[name] = np.load(tmp_path / name / "000016_dynamic.npz")["forecast_px"]
    # person tracks (the default class) keep the default forecaster; two-wheelers get the given one
    np.testing.assert_allclose(runs["person"], runs["default"], atol=1e-6)
    assert np.abs(runs["bike"] - runs["default"]).max() > 5.0
    assert _run(flight, tmp_path / "bad", "--class-forecaster", "bicycle=x.pt") == 2
    assert not (tmp_path / "bad").exists()


def test_sdd_windows_by_sampling_phase_carry_their_class(tmp_path):
    from safeland.dynamic.forecast.data import load_windows

    video = tmp_path / "sdd" / "little" / "video0"
    video.mkdir(parents=True)
    rows = []
    for f in range(0, 12 * 24):  # two agents at 30 fps for 24 samples: a biker and a pedestrian
        rows.append(f'1 {f} 10 {f + 10} 20 {f} 0 0 0 "Biker"')
        rows.append(f'2 {f // 2} 50 {f // 2 + 10} 60 {f} 0 0 0 "Pedestrian"')
    (video / "annotations.txt").write_text("\n".join(rows) + "\n")
    one = load_windows("sdd", tmp_path / "sdd", 8, 12, scene="little")
    two = load_windows("sdd", tmp_path / "sdd", 8, 12, scene="little", phases=2)
    assert len(one["windows"]) == 2 * 5 and len(two["windows"]) > len(one["windows"])
    assert sorted(set(two["labels"].tolist())) == ["Biker", "Pedestrian"] and len(two["labels"]) == len(two["windows"])
    assert len(two["sources"]) == 2 and set(two["recording"].tolist()) == {0, 1}  # one recording per phase
    with pytest.raises(SafelandError, match="phases must be 1..12"):
        load_windows("sdd", tmp_path / "sdd", 8, 12, scene="little", phases=13)


def test_safeland_video_forecasts_each_class_with_the_given_checkpoint(tmp_path, monkeypatch):
    import json

    from safeland.cli import main as cli
    from safeland.dynamic.detect import Detector
    from test_detect import BlobRunner
    from test_video import GSD, _flight, _write_video

    video = _write_video(tmp_path / "flight.mp4", _flight(8))
    monkeypatch.setattr(Detector, "load", classmethod(lambda cls, *a, **k: Detector(BlobRunner(), input_px=640)))
    ckpt = str(_class_checkpoint(tmp_path / "walker.pt", push_m=0.3))
    base = ["video", str(video), "--gsd-m", str(GSD), "--model", "none", "--fps", "5", "--no-progress"]
    last = {}
    for name, extra in (("default", []), ("person", ["--class-forecaster", f"person={ckpt}"]),
                        ("bikes", ["--class-forecaster", f"two_wheeler={ckpt}"])):
        assert cli(base + ["--out", str(tmp_path / name)] + extra) == 0
        rec = json.loads((tmp_path / name / "frames.jsonl").read_text().splitlines()[-1])
        assert rec["forecasts"] and {t["class"] for t in rec["tracks"]} == {"person"}
        last[name] = np.array([f["mean_px"] for f in rec["forecasts"]])
    # the walking agent is a person: a person checkpoint changes its forecast, a two-wheeler one does not
    assert np.abs(last["person"] - last["default"]).max() > 5.0
    np.testing.assert_allclose(last["bikes"], last["default"], atol=0.05)
    assert cli(base + ["--out", str(tmp_path / "bad"), "--class-forecaster", "bicycle=x.pt"]) == 2
    assert cli(base + ["--out", str(tmp_path / "bad"), "--forecaster", "current", "--class-forecaster",
                       f"person={ckpt}"]) == 2
    assert not (tmp_path / "bad").exists()
