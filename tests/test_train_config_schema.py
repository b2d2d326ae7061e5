"""`safeland train` configs are checked against a schema (issue 32): every key of every section of every task is
known (a typo names the nearest valid key), every value has the type its reader needs, and a run whose loss or
weights become non-finite stops with an error and keeps its last finite checkpoint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.training.config import load_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SAFETY, DETECT, FORECAST = CONFIGS / "default.yaml", CONFIGS / "detect_default.yaml", CONFIGS / "forecast.yaml"


def refused(path: Path, overrides: list[str]) -> str:
    """The one-line message with which load_config refuses `path` with `overrides` (never another exception)."""
    with pytest.raises(SafelandError) as info:
        load_config(path, overrides)
    message = str(info.value)
    assert "\n" not in message and str(path) in message, message
    return message


# (config, --set values, what the message must say): each of these returned a config that then crashed or
# misbehaved in training (or raised another exception) before the schema
MALFORMED = [
    (SAFETY, ["train=5"], "train must be a mapping of settings, got 5"),
    (SAFETY, ["model=[1]"], "model must be a mapping of settings"),
    (SAFETY, ["val=[1]"], "val must be a mapping of settings"),
    (SAFETY, ["train.plateau=[1, 2]"], "train.plateau must be a mapping of settings"),
    (SAFETY, ["model.kwargs=[1]"], "model.kwargs must be a mapping"),
    (SAFETY, ["loss.kwargs=3"], "loss.kwargs must be a mapping"),
    (SAFETY, ["model.name=5"], "model.name must be a string"),
    (SAFETY, ["out_dir=[a]"], "out_dir must be"),
    (SAFETY, ["data.root=[1]"], "data.root must be"),
    (SAFETY, ["train.freeze=abc"], "train.freeze must be a list of strings"),
    (SAFETY, ["train.init_keep=5"], "train.init_keep must be a list of strings"),
    (SAFETY, ["train.init_from=5"], "train.init_from must be"),
    (SAFETY, ["train.save_half_best=3"], "train.save_half_best must be true or false"),
    (SAFETY, ["train.optimizer=5"], "train.optimizer must be 'adam' or 'adamw'"),
    (SAFETY, ["train.monitor=[miou]"], "train.monitor must be"),
    (SAFETY, ["train.monitor=loss"], "train.monitor must be"),
    (SAFETY, ["data.augment=maybe"], "data.augment must be true or false"),
    (SAFETY, ["data.target=rank"], "data.target must be 'ranks' or 'scores'"),
    (SAFETY, ["data.resize_px=[a, b]"], "data.resize_px must be"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, repeat: -1}]"], "data.train[0].repeat must be an integer >= 0"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, repeat: 1000000000000}]"], "data.train[0].repeat must be"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, repeat: x}]"], "data.train[0].repeat must be"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, repeat: 1.5}]"], "data.train[0].repeat must be"),
    (SAFETY, ["data.train=[{dataset: 5}]"], "data.train[0].dataset must be a string"),
    (SAFETY, ["data.train=[{root: aeroscapes}]"], "data.train[0] needs a 'dataset'"),
    (SAFETY, ["data.val=[{dataset: aeroscapes, split: [val]}]"], "data.val[0].split must be a string"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, scheme: 5}]"], "data.train[0].scheme must be a string"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, margin_px: x}]"], "data.train[0].margin_px must be a number"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, haze_fraction: 2}]"], "data.train[0].haze_fraction must be"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, label_map: [a]}]"], "data.train[0].label_map must be"),
    (SAFETY, ["data.train=[{dataset: aeroscapes, resize_px: [a, b]}]"], "data.train[0].resize_px must be"),
    (SAFETY, ["train.epochs.x=1"], "train.epochs"),
    (DETECT, ["data.train=[{set: cats_cars, vflip: maybe}]"], "data.train[0].vflip must be true or false"),
    (DETECT, ["data.train=[{root: detection/cats_cars}]"], "data.train[0] needs a 'set'"),
    (DETECT, ["data.train=[{dataset: aeroscapes}]"], "unknown data.train[0] key(s) ['dataset'] (did you mean 'set'?)"),
    (DETECT, ["data.val=[{set: yolo, root: y, names: 5}]"], "data.val[0].names must be"),
    (DETECT, ["train.monitor=miou"], "train.monitor must be"),
    (FORECAST, ["data.sdd=[1]"], "data.sdd must be a mapping of settings"),
    (FORECAST, ["data.eth_ucy=5"], "data.eth_ucy must be a mapping of settings"),
    (FORECAST, ["data.sdd.phases=x"], "data.sdd.phases must be an integer"),
    (FORECAST, ["data.sdd.phases=13"], "data.sdd.phases must be an integer >= 1 and <= 12"),
    (FORECAST, ["data.sdd.labels=5"], "data.sdd.labels must be"),
    (FORECAST, ["data.sdd.train=5"], "data.sdd.train must be"),
    (FORECAST, ["data.eth_ucy.scene=5"], "data.eth_ucy.scene must be a string"),
    (FORECAST, ["data.eth_ucy={scene: eth}"], "data.eth_ucy needs a 'root'"),
    (FORECAST, ["train.speed_scale=x"], "train.speed_scale must be"),
    (FORECAST, ["train.speed_scale=[2, 1]"], "train.speed_scale must be"),
    (FORECAST, ["train.loss=huber"], "train.loss must be 'mse' or 'l2'"),
    (FORECAST, ["train.select=best"], "train.select must be 'ade' or 'ratio'"),
    (FORECAST, ["train.init_from=[1]"], "train.init_from must be"),
    (FORECAST, ["model.heading_frame=3"], "model.heading_frame must be true or false"),
    (FORECAST, ["train.rotate=maybe"], "train.rotate must be true or false"),
    (FORECAST, ["out_dir=[a]"], "out_dir must be"),
]


@pytest.mark.parametrize("path,overrides,says", MALFORMED, ids=lambda v: v.name if isinstance(v, Path) else None)
def test_malformed_settings_are_refused_naming_the_key(path, overrides, says):
    message = refused(path, overrides)
    assert says in message and "fix the config" in message, message


def test_malformed_files_are_refused_as_their_set_is(tmp_path):
    """The same checks hold for what a file says, not only for --set values."""
    base = yaml.safe_load(SAFETY.read_text())
    for section, value, says in (("train", {**base["train"], "plateau": 0.1}, "train.plateau must be a mapping"),
                                 ("data", {**base["data"], "train": [{"dataset": "aeroscapes", "repeat": -2}]},
                                  "data.train[0].repeat must be"),
                                 ("data", {**base["data"], "val": ["aeroscapes"]}, "data.val[0] must be a mapping")):
        path = tmp_path / f"{section}.yaml"
        path.write_text(yaml.safe_dump({**base, section: value}))
        assert says in refused(path, [])


# (config, --set of a misspelt key, the section named in the message, the misspelt key, the nearest valid key)
TYPOS = [
    (SAFETY, "sede=1", "", "sede", "seed"),
    (SAFETY, "model.nmae=x", "model ", "nmae", "name"),
    (SAFETY, "loss.kwrags={}", "loss ", "kwrags", "kwargs"),
    (SAFETY, "data.crop_pxx=64", "data ", "crop_pxx", "crop_px"),
    (SAFETY, "train.epcohs=3", "train ", "epcohs", "epochs"),
    (SAFETY, "train.plateau.patiense=2", "train.plateau ", "patiense", "patience"),
    (SAFETY, "val.max_image=3", "val ", "max_image", "max_images"),
    (SAFETY, "data.train=[{dataset: aeroscapes, repet: 2}]", "data.train[0] ", "repet", "repeat"),
    (SAFETY, "data.val=[{dataset: aeroscapes, label_mapp: x}]", "data.val[0] ", "label_mapp", "label_map"),
    (DETECT, "data.full_frame=640", "data ", "full_frame", "full_frame_px"),
    (DETECT, "data.train=[{set: cats_cars, vfilp: false}]", "data.train[0] ", "vfilp", "vflip"),
    (DETECT, "train.lrr=0.1", "train ", "lrr", "lr"),
    (FORECAST, "obss=8", "", "obss", "obs"),
    (FORECAST, "model.hiden=8", "model ", "hiden", "hidden"),
    (FORECAST, "train.mirorr=true", "train ", "mirorr", "mirror"),
    (FORECAST, "data.eth_ucyy={root: x}", "data ", "eth_ucyy", "eth_ucy"),
    (FORECAST, "data.eth_ucy.scne=eth", "data.eth_ucy ", "scne", "scene"),
    (FORECAST, "data.sdd.phase=2", "data.sdd ", "phase", "phases"),
]


@pytest.mark.parametrize("path,setting,section,typo,nearest", TYPOS,
                         ids=lambda v: v.name if isinstance(v, Path) else None)
def test_a_misspelt_key_names_the_nearest_valid_one(path, setting, section, typo, nearest):
    message = refused(path, [setting])
    assert f"unknown {section}key(s) ['{typo}']" in message and f"did you mean '{nearest}'" in message, message


def test_detect_only_keys_are_unknown_to_a_safety_config_and_kwargs_stay_open():
    assert "unknown data key(s) ['full_frame_px']" in refused(SAFETY, ["data.full_frame_px=640"])
    # model.kwargs and loss.kwargs go to the constructors, whose signatures the model registry checks
    cfg = load_config(SAFETY, ["model.kwargs.anything=1", "loss.kwargs={whatever: 2}"])
    assert cfg["model"]["kwargs"]["anything"] == 1 and cfg["loss"]["kwargs"] == {"whatever": 2}


def test_detect_config_without_crop_gets_the_detector_defaults():
    """data.crop_px / full_frame_px left null in a detect config take DETECT_DEFAULTS (int(None) crashed)."""
    cfg = load_config(DETECT, ["data.crop_px=null", "data.full_frame_px=null"])
    assert cfg["data"]["crop_px"] == 320 and cfg["data"]["full_frame_px"] == 640


def test_out_dir_base_and_monitors(tmp_path):
    """--out 2024 (a YAML number) is a folder name; `base: null` is no base and a base given by --set, which
    comes after the file is read, is refused; every monitor the loop can read loads, an error is minimised."""
    from safeland.training.loop import _better

    assert load_config(SAFETY, ["out_dir=2024"])["out_dir"] == "2024"
    assert load_config(FORECAST, ["out_dir=2024"])["out_dir"] == "2024"
    child = tmp_path / "child.yaml"
    child.write_text(f"base: null\n{SAFETY.read_text()}")
    assert "base" not in load_config(child)
    with pytest.raises(SafelandError, match="base"):
        load_config(SAFETY, ["base=other.yaml"])
    for monitor in ("miou", "acc", "dice", "mse", "mae", "amse_very_unsafe", "amse_total"):
        assert load_config(SAFETY, [f"train.monitor={monitor}"])["train"]["monitor"] == monitor
    assert load_config(DETECT, ["train.monitor=map50_95"])["train"]["monitor"] == "map50_95"
    assert _better("amse_very_unsafe", 0.5, 1.0) and not _better("amse_very_unsafe", 1.0, 0.5)
    assert _better("miou", 0.6, 0.5) and _better("mse", 0.1, 0.2)


def test_cli_refuses_a_typo_in_one_line_with_exit_2(tmp_path, capsys):
    from test_train import make_folder_dataset, tiny_config

    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(tiny_config(make_folder_dataset(tmp_path / "d", n=2), tmp_path / "run")))
    for setting, says in (("train.epcohs=3", "did you mean 'epochs'"), ("train=5", "train must be a mapping"),
                          ("data.train=[{dataset: folder, repeat: -1}]", "repeat must be")):
        assert main(["train", str(cfg), "--set", setting, "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and says in err and str(cfg) in err, err
    assert not (tmp_path / "run").exists()


# ---- non-finite training ---------------------------------------------------------------------------------------

def _finite_checkpoint(path: Path) -> bool:
    from safeland.models import read_checkpoint

    sd = read_checkpoint(path)["state_dict"]
    return all(bool(torch.isfinite(v).all()) for v in sd.values() if v.is_floating_point())


def _tensors(x):
    if isinstance(x, torch.Tensor):
        yield x
    elif isinstance(x, dict):
        for v in x.values():
            yield from _tensors(v)
    elif isinstance(x, (list, tuple)):
        for v in x:
            yield from _tensors(v)


def _poison_safety_loss(monkeypatch, from_call: int) -> None:
    """From its `from_call`-th call on, the loss keeps its finite value but its gradient is NaN (sqrt at 0),
    so the weights become NaN at that step while the loss of that step still looks fine."""
    import safeland.models as models

    real, calls = models.create_loss, [0]

    def create_loss(*args, **kwargs):
        fn = real(*args, **kwargs)

        def loss(outputs, batch):
            value, logs = fn(outputs, batch)
            calls[0] += 1
            if calls[0] >= from_call:
                s = next(t for t in _tensors(outputs) if t.requires_grad).sum()
                value = value + torch.sqrt(s - s.detach())
            return value, logs
        return loss

    monkeypatch.setattr(models, "create_loss", create_loss)


def _safety_config(tmp_path: Path, **train_over) -> tuple[Path, dict]:
    from test_train import make_folder_dataset, tiny_config

    cfg = tiny_config(make_folder_dataset(tmp_path / "d", n=4), tmp_path / "run", **train_over)
    return tmp_path / "c.yaml", cfg


def test_nan_weights_stop_a_safety_run_and_keep_the_last_finite_checkpoint(tmp_path, capsys, monkeypatch):
    from safeland.models import read_checkpoint

    path, cfg = _safety_config(tmp_path, epochs=2)  # 2 steps an epoch, a checkpoint every step
    path.write_text(yaml.safe_dump(cfg))
    _poison_safety_loss(monkeypatch, from_call=3)  # the weights become NaN at step 3
    assert main(["train", str(path), "--no-progress"]) == 2
    last = tmp_path / "run" / "last.pt"
    assert _finite_checkpoint(last) and read_checkpoint(last)["extra"]["train_state"]["step"] == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "non-finite" in err and "last.pt" in err, err
    assert _finite_checkpoint(tmp_path / "run" / "best.pt")


def test_nan_weights_at_the_last_step_do_not_report_success(tmp_path, capsys, monkeypatch):
    """No validation set: the last weights would become best.pt; NaN ones must not, and the run must fail."""
    path, cfg = _safety_config(tmp_path, epochs=1, steps_per_epoch=3, ckpt_every_steps=None)
    cfg["data"]["val"] = []
    path.write_text(yaml.safe_dump(cfg))
    _poison_safety_loss(monkeypatch, from_call=3)
    assert main(["train", str(path), "--no-progress"]) == 2
    assert "non-finite" in capsys.readouterr().err
    for name in ("best.pt", "last.pt"):
        assert not (tmp_path / "run" / name).exists() or _finite_checkpoint(tmp_path / "run" / name)


def test_a_huge_learning_rate_stops_a_safety_run(tmp_path, capsys):
    path, cfg = _safety_config(tmp_path, lr=1e30)
    path.write_text(yaml.safe_dump(cfg))
    assert main(["train", str(path), "--no-progress"]) == 2
    assert "train.lr" in capsys.readouterr().err
    last = tmp_path / "run" / "last.pt"
    assert not last.exists() or _finite_checkpoint(last)


def _forecast_config(tmp_path: Path, epochs: int, lr: float = 0.005) -> Path:
    from test_forecast import _tiny_config

    path = _tiny_config(tmp_path, epochs=epochs)
    path.write_text(path.read_text().replace("lr: 0.005", f"lr: {lr:.1e}"))
    return path


def test_a_nan_loss_stops_a_forecast_run_and_keeps_the_last_finite_checkpoint(tmp_path, capsys, monkeypatch,
                                                                               one_thread):
    import safeland.training.forecast as forecast
    from safeland.models import read_checkpoint

    path = _forecast_config(tmp_path, epochs=3)
    real, calls = forecast.make_loss, [0]
    per_epoch = []

    def make_loss(name):
        fn = real(name)

        def loss(p, t):
            calls[0] += 1
            if per_epoch and calls[0] > per_epoch[0]:  # every batch after the first epoch: NaN
                return fn(p, t) * float("nan")
            return fn(p, t)
        return loss

    monkeypatch.setattr(forecast, "make_loss", make_loss)
    # the tiny data gives one batch an epoch; measure it with a clean one-epoch run first
    assert main(["train", str(path), "--no-progress", "--set", "train.epochs=1", "--out", str(tmp_path / "m")]) == 0
    per_epoch.append(calls[0])
    calls[0] = 0
    capsys.readouterr()
    assert main(["train", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "non-finite" in err and "last.pt" in err, err
    run = tmp_path / "run"
    assert _finite_checkpoint(run / "last.pt") and read_checkpoint(run / "last.pt")["extra"]["epoch"] == 0
    assert not (run / "model.pt").exists() and not (run / "summary.json").exists()


def test_a_huge_learning_rate_stops_a_forecast_run(tmp_path, capsys, one_thread):
    path = _forecast_config(tmp_path, epochs=2, lr=1e30)
    assert main(["train", str(path), "--no-progress"]) == 2
    assert "non-finite" in capsys.readouterr().err
    for name in ("last.pt", "best.pt"):
        p = tmp_path / "run" / name
        assert not p.exists() or _finite_checkpoint(p)
    assert not (tmp_path / "run" / "model.pt").exists()


def test_finite_runs_still_train(tmp_path, one_thread):
    """The guard costs nothing to a healthy run: a tiny forecaster trains and its weights are finite."""
    from safeland.training.train import train

    summary = train(load_config(_forecast_config(tmp_path, epochs=1)), quiet=True)
    assert np.isfinite(summary["val_ade_m"]) and _finite_checkpoint(tmp_path / "run" / "model.pt")
