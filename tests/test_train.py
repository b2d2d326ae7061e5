"""Training loop on a tiny synthetic dataset: loss goes down, checkpoints, exact resume, DDP with 2 processes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from PIL import Image

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.models import load_model, read_checkpoint
from safeland.training.settings import apply_overrides
from safeland.training.data import epoch_order
from safeland.training.config import load_config
from safeland.training.train import train
from tiny import TINY_OR_SLZNET

TINY = dict(mode="rgb", **TINY_OR_SLZNET, head_stride=8)
# sim label map: grass (id 3) is very safe, person (id 10) very unsafe, road (id 1) safe.
CLASSES = {3: (0, 160, 0), 10: (255, 0, 0), 1: (128, 64, 128)}


def make_folder_dataset(root: Path, n: int = 8, size: int = 64, seed: int = 0) -> Path:
    """n images: a grass background with a red 'person' block and a road stripe; masks hold sim class ids."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True)
    (root / "masks").mkdir()
    for i in range(n):
        mask = np.full((size, size), 3, np.uint8)
        y, x = rng.integers(0, size - 20, 2)
        mask[y:y + 20, x:x + 20] = 10
        mask[:, rng.integers(0, size - 8):][:, :8] = 1
        img = np.zeros((size, size, 3), np.float64)
        for cid, colour in CLASSES.items():
            img[mask == cid] = colour
        img = np.clip(img + rng.normal(0, 10, img.shape), 0, 255).astype(np.uint8)
        Image.fromarray(img).save(root / "images" / f"seq_{i:03d}.png")
        Image.fromarray(mask).save(root / "masks" / f"seq_{i:03d}.png")
    return root


def tiny_config(data_root: Path, out_dir: Path, **train_over) -> dict:
    entry = {"dataset": "folder", "root": str(data_root), "split": "all", "label_map": "sim"}
    cfg = {
        "seed": 3, "out_dir": str(out_dir),
        "model": {"name": "or-slznet", "kwargs": TINY},
        "loss": {"kwargs": {"alpha": 1.0, "beta": 3.0}},
        "data": {"crop_px": 32, "augment": True, "train": [entry], "val": [entry]},
        "train": {"epochs": 2, "batch_size": 2, "lr": 5e-3, "ckpt_every_steps": 1, "threads": 1, **train_over},
    }
    return cfg


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return make_folder_dataset(tmp_path_factory.mktemp("synth"))


def _write(cfg: dict, path: Path) -> Path:
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_loss_goes_down_and_checkpoints_load(data_root, tmp_path):
    cfg = load_config(_write(tiny_config(data_root, tmp_path / "run", epochs=4), tmp_path / "c.yaml"))
    summary = train(cfg, quiet=True)
    losses = [h["train_loss"] for h in summary["history"]]
    assert len(losses) == 4 and losses[-1] < losses[0]
    assert summary["steps"] == 4 * 4  # 8 samples / batch 2 per epoch
    for name in ("best.pt", "last.pt"):
        model = load_model(tmp_path / "run" / name)
        assert model.output_kind == "ordinal" and not model.training
    ckpt = read_checkpoint(tmp_path / "run" / "best.pt")
    assert ckpt["config"]["train"]["epochs"] == 4
    assert 0.0 <= ckpt["metrics"]["val"]["miou"] <= 1.0
    assert (tmp_path / "run" / "log.jsonl").read_text().count("\n") == 4


def test_resume_after_interruption_matches_uninterrupted_run(data_root, tmp_path):
    cfg_a = load_config(_write(tiny_config(data_root, tmp_path / "a"), tmp_path / "a.yaml"))
    cfg_b = load_config(_write(tiny_config(data_root, tmp_path / "b"), tmp_path / "b.yaml"))
    train(cfg_a, quiet=True)
    # "kill" run b after step 5 = one step into epoch 2 (4 steps per epoch), right after its checkpoint
    stopped = train(cfg_b, stop_after_steps=5, quiet=True)
    assert stopped["stopped"] and stopped["steps"] == 5
    state = torch.load(tmp_path / "b" / "last.pt", weights_only=False)["extra"]["train_state"]
    assert (state["epoch"], state["batch"], state["step"]) == (1, 1, 5)
    resumed = train(cfg_b, resume=True, quiet=True)
    assert resumed["steps"] == 8
    sa = torch.load(tmp_path / "a" / "last.pt", weights_only=False)
    sb = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    for k, v in sa["state_dict"].items():
        assert torch.equal(v, sb["state_dict"][k]), k
    oa, ob = sa["extra"]["train_state"]["optimizer"]["state"], sb["extra"]["train_state"]["optimizer"]["state"]
    assert all(torch.equal(oa[i]["exp_avg"], ob[i]["exp_avg"]) for i in oa)


def test_resumed_epoch_logs_the_loss_of_all_its_steps(data_root, tmp_path):
    logs = {}
    for name, stop in (("a", None), ("b", 6)):  # b "killed" two steps into epoch 2 of 4 steps, then resumed
        cfg = load_config(_write(tiny_config(data_root, tmp_path / name), tmp_path / f"{name}.yaml"))
        if stop:
            train(cfg, stop_after_steps=stop, quiet=True)
            cfg = load_config(tmp_path / f"{name}.yaml")
        train(cfg, resume=stop is not None, quiet=True)
        logs[name] = [json.loads(line) for line in (tmp_path / name / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in logs["b"]] == [1, 2]
    for ra, rb in zip(logs["a"], logs["b"]):
        assert rb["train_loss"] == pytest.approx(ra["train_loss"], rel=1e-6)


def test_config_overrides_and_errors(data_root, tmp_path):
    cfg = apply_overrides({"train": {"epochs": 1}}, ["train.epochs=3", "train.plateau.patience=2", "seed=7"])
    assert cfg["train"]["epochs"] == 3 and cfg["train"]["plateau"]["patience"] == 2 and cfg["seed"] == 7
    with pytest.raises(SafelandError, match="KEY=VALUE"):
        apply_overrides({}, ["train.epochs"])
    with pytest.raises(SafelandError, match="no such config"):
        load_config(tmp_path / "missing.yaml")
    base = _write(tiny_config(data_root, tmp_path / "r"), tmp_path / "base.yaml")
    child = tmp_path / "child.yaml"
    child.write_text(f"base: {base.name}\ntrain: {{epochs: 5}}\n")
    merged = load_config(child)
    assert merged["train"]["epochs"] == 5 and merged["train"]["batch_size"] == 2
    with pytest.raises(SafelandError, match=r"train.epochs must be an integer >= 1"):
        load_config(base, ["train.epochs=0"])
    with pytest.raises(SafelandError, match="resume"):
        train(load_config(base, [f"out_dir={tmp_path / 'empty'}"]), resume=True, quiet=True)
    assert not (tmp_path / "empty").exists()  # a run that cannot start leaves no run folder
    with pytest.raises(SafelandError, match="no such folder"):
        train(load_config(base, [f"out_dir={tmp_path / 'nodata'}", f"data.train=[{{dataset: folder, root: "
                                 f"{tmp_path / 'missing'}, split: all, label_map: sim}}]"]), quiet=True)
    assert not (tmp_path / "nodata").exists()
    np.testing.assert_array_equal(epoch_order(10, 0, 1), epoch_order(10, 0, 1))
    assert not np.array_equal(epoch_order(10, 0, 1), epoch_order(10, 0, 2))


def test_gaussian_margin_reaches_regression_targets(data_root, tmp_path):
    """data.margin_sigma_px blurs the safe side of the 3-grade training targets (Ch. 3); ranks refuse it."""
    from safeland.training.data import build_dataset

    cfg = tiny_config(data_root, tmp_path / "reg")
    cfg["model"] = {"name": "slz-regression", "kwargs": {"encoder": "plain", "pretrained": False}}
    cfg["data"]["target"] = "scores"
    cfg["loss"] = {"kwargs": {"kind": "mae"}}
    plain = load_config(_write(cfg, tmp_path / "reg.yaml"))
    soft = load_config(tmp_path / "reg.yaml", ["data.margin_sigma_px=4"])

    def targets(c):
        ds = build_dataset(c, c["data"]["train"], training=True, with_dfi=False)
        return np.concatenate([ds[i]["scores"].numpy().ravel() for i in range(4)])

    assert set(np.unique(targets(plain))) <= {0.0, 0.5, 1.0}
    t = targets(soft)
    assert ((t > 0.5) & (t < 1.0)).mean() > 0.05  # safe ground ramps down near the person and the road
    assert t.min() == 0.0  # unsafe pixels keep their value
    train(soft, quiet=True)  # and a regression model trains on them
    with pytest.raises(SafelandError, match="score targets only"):
        load_config(_write(tiny_config(data_root, tmp_path / "r2"), tmp_path / "r2.yaml"),
                    ["data.margin_sigma_px=4"])


def test_cli_train_in_process(data_root, tmp_path, capsys):
    cfg = _write(tiny_config(data_root, tmp_path / "cli"), tmp_path / "c.yaml")
    assert main(["train", str(cfg), "--set", "train.epochs=1", "--no-progress"]) == 0
    assert "trained 4 steps" in capsys.readouterr().out
    assert main(["train", str(tmp_path / "nope.yaml")]) == 2
    # the same folder again: refused, the trained checkpoints kept, unless --resume or --overwrite
    best = (tmp_path / "cli" / "best.pt").read_bytes()
    assert main(["train", str(cfg), "--set", "train.epochs=1", "--no-progress"]) == 2
    assert "--overwrite" in capsys.readouterr().err and (tmp_path / "cli" / "best.pt").read_bytes() == best
    assert main(["train", str(cfg), "--set", "train.epochs=1", "--no-progress", "--overwrite"]) == 0


def test_ddp_two_processes_gloo(data_root, tmp_path):
    cfg = _write(tiny_config(data_root, tmp_path / "ddp"), tmp_path / "ddp.yaml")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
         "-m", "safeland", "train", str(cfg), "--no-progress"],
        capture_output=True, text=True, timeout=240, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    state = torch.load(tmp_path / "ddp" / "last.pt", weights_only=False)["extra"]["train_state"]
    assert state["world_size"] == 2
    # 8 samples, batch 2 per process x 2 processes -> 2 steps per epoch (the data were sharded)
    assert state["step"] == 4
    assert len(state["rng"]) == 2  # each process's RNG state is kept for resuming
    load_model(tmp_path / "ddp" / "best.pt")


def test_fine_tune_starts_from_the_given_checkpoint(data_root, tmp_path):
    train(load_config(_write(tiny_config(data_root, tmp_path / "a", epochs=1), tmp_path / "a.yaml")), quiet=True)
    source = tmp_path / "a" / "last.pt"
    # lr 0: the optimiser cannot move the weights, so the fine-tuned run must hold exactly the source's
    cfg = tiny_config(data_root, tmp_path / "ft", epochs=1, steps_per_epoch=1, lr=0.0, init_from=str(source))
    train(load_config(_write(cfg, tmp_path / "ft.yaml")), quiet=True)
    src, ft = load_model(source), load_model(tmp_path / "ft" / "last.pt")
    for (name, p_src), (_, p_ft) in zip(src.named_parameters(), ft.named_parameters()):
        assert torch.equal(p_src, p_ft), name
    wrong_arch = tiny_config(data_root, tmp_path / "w", init_from=str(source))
    wrong_arch["model"] = {"name": "slz-regression", "kwargs": {"encoder": "plain", "pretrained": False}}
    with pytest.raises(SafelandError, match="holds a 'or-slznet' model"):
        train(load_config(_write(wrong_arch, tmp_path / "w.yaml")), quiet=True)
    wrong_kwargs = tiny_config(data_root, tmp_path / "k", init_from=str(source))
    wrong_kwargs["model"]["kwargs"] = {**TINY, "bottleneck": 24}
    with pytest.raises(SafelandError, match="do not fit model.kwargs"):
        train(load_config(_write(wrong_kwargs, tmp_path / "k.yaml")), quiet=True)
    with pytest.raises(SafelandError, match="no such checkpoint"):
        train(load_config(_write(tiny_config(data_root, tmp_path / "m", init_from=str(tmp_path / "nope.pt")),
                                 tmp_path / "m.yaml")), quiet=True)


def test_init_keep_puts_a_new_encoder_under_the_checkpoints_decoder(tmp_path):
    # train.init_keep: a Lite1 encoder (21 blocks) under a Lite0 model's decoder and heads (same skip widths)
    from safeland.models import create_model, save_checkpoint
    from safeland.training.loop import init_weights, name_prefixes

    kw = dict(mode="rgb", pretrained=False, head_stride=8)
    torch.manual_seed(0)
    source = create_model("or-slznet", rgb_encoder="lite0", **kw)
    save_checkpoint(tmp_path / "lite0.pt", source)
    torch.manual_seed(1)
    target = create_model("or-slznet", rgb_encoder="lite1", **kw)
    own = {k: v.clone() for k, v in target.state_dict().items()}
    with pytest.raises(SafelandError, match="do not fit model.kwargs.*init_keep"):  # the encoders still differ
        init_weights(create_model("or-slznet", rgb_encoder="lite1", **kw), tmp_path / "lite0.pt", "or-slznet",
                     ("heads.",))
    init_weights(target, tmp_path / "lite0.pt", "or-slznet", ("rgb_encoder.",))
    src = source.state_dict()
    for k, v in target.state_dict().items():
        expected = own[k] if k.startswith("rgb_encoder.") else src[k]
        assert torch.equal(v, expected), k
    assert any(not torch.equal(own[k], src[k]) for k in src if not k.startswith("rgb_encoder."))
    with pytest.raises(SafelandError, match="matches no weight name"):
        init_weights(target, tmp_path / "lite0.pt", "or-slznet", ("encoder_typo.",))
    with pytest.raises(SafelandError, match="train.init_keep must be a list"):
        name_prefixes({"init_keep": "rgb_encoder."}, "init_keep")
    assert name_prefixes({}, "freeze") == ()
