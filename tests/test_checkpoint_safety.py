"""No checkpoint is ever unpickled in full: a .pt whose pickle runs code is refused on every path that reads one.

The payload writes a marker file when unpickled; the control test proves it does so under a full
`torch.load`, so each test below would fail if its path still unpickled arbitrary objects.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

from safeland.cli import main
from safeland.errors import SafelandError


class _Payload:
    """Unpickling this calls exec(...), which writes `marker`: what an attacker's checkpoint would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def write_evil(path, marker, fmt: str) -> str:
    """A checkpoint that passes every format check (format, version, spec, state_dict) and carries the payload."""
    torch.save({"format": fmt, "version": 1, "spec": {"name": "or-slznet"}, "state_dict": {},
                "model": {}, "obs_len": 8, "pred_len": 12, "payload": _Payload(marker)}, path)
    return str(path)


@pytest.fixture
def evil(tmp_path):
    """(safety-model checkpoint, forecast checkpoint, marker path)."""
    from safeland.models.checkpoint import FORMAT, LEGACY_FORECAST_FORMAT

    marker = tmp_path / "PAYLOAD_RAN"
    return (write_evil(tmp_path / "evil_model.pt", marker, FORMAT),
            write_evil(tmp_path / "evil_forecast.pt", marker, LEGACY_FORECAST_FORMAT), marker)


def test_control_the_payload_runs_under_a_full_unpickle(evil):
    _, path, marker = evil
    torch.load(path, weights_only=False)
    assert marker.read_text() == "ran"


def _assert_refused(rc, capsys, marker, path):
    err = capsys.readouterr().err.strip()
    assert not marker.exists(), "the checkpoint's pickle ran code"
    assert rc == 2
    assert len(err.splitlines()) == 1 and str(path) in err and "refuses to unpickle" in err, err


def _mot_file(path):
    # 3 pedestrians walking for 30 frames: enough windows for obs 8 + pred 12
    rows = [f"{f},{i},{100 + 3 * f + 40 * i},{200 + 2 * f},10,20,1,-1,-1,-1\n" for f in range(1, 31) for i in (1, 2, 3)]
    path.write_text("".join(rows))
    return str(path)


def _image(path, size=64):
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (size, size, 3), dtype=np.uint8)).save(path)
    return str(path)


def test_cli_forecast_paths_refuse_the_payload(evil, tmp_path, capsys):
    _, bad, marker = evil
    mot = _mot_file(tmp_path / "gt.txt")
    cases = [
        ["forecast-eval", "--dataset", "mot", "--root", mot, "--m-per-px", "0.05", "--model", bad],
        ["forecast-ensemble", bad, bad, "--out", str(tmp_path / "ens.pt")],
    ]
    for argv in cases:
        _assert_refused(main(argv), capsys, marker, bad)
    assert not (tmp_path / "ens.pt").exists()


def test_cli_model_paths_refuse_the_payload(evil, tmp_path, capsys):
    from test_train import make_folder_dataset

    bad, _, marker = evil
    data = str(make_folder_dataset(tmp_path / "data", n=2))
    img = _image(tmp_path / "a.png")
    frames = tmp_path / "frames"
    frames.mkdir()
    for f in (1, 2):
        _image(frames / f"{f:06d}.png")
    tracks = tmp_path / "tracks.txt"
    tracks.write_text("1,1,10,10,5,10,1,-1,-1,-1\n2,1,11,10,5,10,1,-1,-1,-1\n")
    cases = [
        ["map", img, "--out", str(tmp_path / "maps"), "--model", bad],
        ["export", "--model", bad, "--onnx", str(tmp_path / "m.onnx")],
        ["evaluate", "--model", bad, "--dataset", "folder", "--root", data, "--split", "all", "--label-map", "sim"],
        ["evaluate-landing", "--model", bad, "--dataset", "folder", "--root", data, "--split", "all",
         "--label-map", "sim"],
        ["dynamic", "--tracks", str(tracks), "--images", str(frames), "--out", str(tmp_path / "dyn"),
         "--model", bad, "--gsd-m", "0.05", "--forecaster", "current"],
    ]
    for argv in cases:
        _assert_refused(main(argv), capsys, marker, bad)
    assert not (tmp_path / "maps").exists() and not (tmp_path / "m.onnx").exists()


def test_safety_training_resume_and_init_from_refuse_the_payload(evil, tmp_path, capsys):
    from test_train import make_folder_dataset, tiny_config

    bad, _, marker = evil
    data = make_folder_dataset(tmp_path / "data", n=4)
    run = tmp_path / "run"
    run.mkdir()
    (run / "last.pt").write_bytes(open(bad, "rb").read())
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(tiny_config(data, run, epochs=1)))
    _assert_refused(main(["train", str(cfg), "--resume", "--no-progress"]), capsys, marker, run / "last.pt")
    cfg.write_text(yaml.safe_dump(tiny_config(data, tmp_path / "run2", epochs=1, init_from=bad)))
    _assert_refused(main(["train", str(cfg), "--no-progress"]), capsys, marker, bad)


def test_forecast_training_resume_and_init_from_refuse_the_payload(evil, tmp_path, capsys):
    from test_forecast import _tiny_config

    _, bad, marker = evil
    cfg = _tiny_config(tmp_path, epochs=1)
    run = tmp_path / "run"
    run.mkdir()
    (run / "last.pt").write_bytes(open(bad, "rb").read())
    _assert_refused(main(["forecast-train", str(cfg), "--resume", "--no-progress"]), capsys, marker,
                    run / "last.pt")
    _assert_refused(main(["forecast-train", str(cfg), "--no-progress", "--out", str(tmp_path / "run2"),
                          "--set", f"train.init_from={bad}"]), capsys, marker, bad)


def test_library_loaders_refuse_the_payload(evil):
    from safeland.models.onnx import checkpoint_metadata
    from safeland.dynamic.forecast import load_predictor
    from safeland.dynamic.forecast.live import LiveForecaster
    from safeland.static.predictor import Predictor
    from safeland.models import load_model

    bad_model, bad_forecast, marker = evil
    for call in (lambda: load_predictor(bad_forecast), lambda: LiveForecaster(bad_forecast),
                 lambda: load_model(bad_model), lambda: Predictor.load(bad_model)):
        with pytest.raises(SafelandError, match="refuses to unpickle"):
            call()
    from safeland.models import create_model
    from tiny import TINY_OR_SLZNET

    # export's metadata read of a checkpoint: nothing ran, so no training config was found in it
    assert checkpoint_metadata(create_model("or-slznet", mode="rgb", **TINY_OR_SLZNET),
                               bad_model)["resize_short_px"] is None
    assert not marker.exists()


def test_shipped_checkpoints_load_safely():
    from safeland.io import read_torch_file
    from safeland.models.checkpoint import DEFAULT_WEIGHTS as MODEL
    from safeland.dynamic.forecast.seq2seq import DEFAULT_WEIGHTS as FORECAST

    for path in (MODEL, FORECAST):
        assert isinstance(read_torch_file(path, "reinstall safeland"), dict)
