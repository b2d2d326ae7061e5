"""Seq2seq ensembles (members averaged at predict time), fine-tuning (train.init_from) and train.select."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.dynamic.forecast import data as fdata
from safeland.models.seq2seq import Seq2SeqEnsemble, build_model
from safeland.dynamic.forecast.seq2seq import Seq2SeqPredictor, load_predictor
from safeland.models import read_checkpoint
from safeland.training.forecast import val_scores


def _tracks(n, rng, steps=20):
    """Circular arcs at 0.3-0.6 m/step (the same family as tests/test_forecast.py)."""
    speed = rng.uniform(0.3, 0.6, n)
    turn = rng.uniform(0.08, 0.16, n) * rng.choice([-1, 1], n)
    heading = rng.uniform(0, 2 * np.pi, n)[:, None] + turn[:, None] * np.arange(steps)[None]
    v = np.stack([np.cos(heading), np.sin(heading)], -1) * speed[:, None, None]
    return np.cumsum(v, axis=1) + rng.normal(size=(n, 1, 2)) * 5


def _member(seed: int):
    torch.manual_seed(seed)
    m = build_model({"hidden": 16, "embed": 8})
    torch.nn.init.normal_(m.head.weight, std=0.3)  # not constant velocity, so members differ
    return m.eval()


def test_ensemble_is_the_mean_of_its_members():
    a, b, c = _member(0), _member(1), _member(2)
    obs = _tracks(5, np.random.default_rng(0), 8)
    singles = [Seq2SeqPredictor(m, 8, 12).predict(obs).mean for m in (a, b, c)]
    assert np.abs(singles[0] - singles[1]).max() > 1e-3  # the members really differ
    ens = Seq2SeqPredictor(Seq2SeqEnsemble([a, b, c]), 8, 12).predict(obs).mean
    np.testing.assert_allclose(ens, np.mean(singles, axis=0), atol=1e-5)
    with pytest.raises(SafelandError, match="at least one member"):
        Seq2SeqEnsemble([])


def _config(tmp_path: Path, out: str, extra_train: str = "") -> Path:
    rng = np.random.default_rng(2)
    root = tmp_path / "eth_ucy"
    if not root.exists():
        for scene in fdata.ETH_UCY_SCENES:
            for split, n in (("train", 24), ("val", 6), ("test", 6)):
                d = root / scene / split
                d.mkdir(parents=True)
                tracks = _tracks(n, rng)
                rows = [f"{t * 10}\t{i}\t{x:.4f}\t{y:.4f}\n" for i in range(n) for t, (x, y) in enumerate(tracks[i])]
                (d / f"{scene}_{split}.txt").write_text("".join(rows))
    cfg = tmp_path / f"{out}.yaml"
    cfg.write_text(f"task: forecast\nout_dir: {tmp_path / out}\nobs: 8\npred: 12\nmodel: {{hidden: 16, embed: 8}}\n"
                   f"train: {{epochs: 1, batch_size: 32, lr: 0.005{extra_train}}}\n"
                   f"data:\n  eth_ucy: {{root: {root}, scene: eth}}\n")
    return cfg


def test_ensemble_cli_roundtrip_and_errors(tmp_path, capsys):
    cfg = _config(tmp_path, "run")
    for seed in (0, 1):
        assert main(["forecast-train", str(cfg), "--no-progress", "--seed", str(seed), "--out",
                     str(tmp_path / f"s{seed}")]) == 0
    assert read_checkpoint(tmp_path / "s1" / "model.pt")["config"]["train"]["seed"] == 1
    members = [str(tmp_path / f"s{s}" / "model.pt") for s in (0, 1)]
    capsys.readouterr()
    out = tmp_path / "ens.pt"
    assert main(["forecast-ensemble", *members, "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.split("\n", 1)[1])  # first line is the log line
    assert len(summary["member_val"]) == 2 and len(summary["sigma_m"]) == 12
    ens = load_predictor(out)
    assert ens.info["members"] == 2 and isinstance(ens.model, Seq2SeqEnsemble)
    obs = _tracks(4, np.random.default_rng(3), 8)
    singles = [load_predictor(m).predict(obs).mean for m in members]
    np.testing.assert_allclose(ens.predict(obs).mean, np.mean(singles, axis=0), atol=1e-5)
    assert ens.predict(obs).sigma.shape == (4, 12)  # one row per track: its speed bin
    # the evaluation CLI takes an ensemble like any checkpoint
    assert main(["forecast-eval", "--dataset", "eth_ucy", "--root", str(tmp_path / "eth_ucy"), "--scene", "eth",
                 "--model", str(out)]) == 0
    # errors: one member, an ensemble as a member, members with different models
    assert main(["forecast-ensemble", members[0], "--out", str(tmp_path / "x.pt")]) == 2
    assert "at least two" in capsys.readouterr().err
    assert main(["forecast-ensemble", str(out), members[0], "--out", str(tmp_path / "x.pt")]) == 2
    assert "already an ensemble" in capsys.readouterr().err
    other = _config(tmp_path, "big")
    other.write_text(other.read_text().replace("hidden: 16", "hidden: 12"))
    assert main(["forecast-train", str(other), "--no-progress"]) == 0
    assert main(["forecast-ensemble", members[0], str(tmp_path / "big" / "model.pt"), "--out",
                 str(tmp_path / "x.pt")]) == 2
    assert "must share obs, pred and model" in capsys.readouterr().err


def test_init_from_starts_at_the_given_weights(tmp_path, capsys):
    base = _config(tmp_path, "base")
    assert main(["forecast-train", str(base), "--no-progress"]) == 0
    base_sd = read_checkpoint(tmp_path / "base" / "model.pt")["state_dict"]
    # lr 0 (cosine floor 0 too): the fine-tune keeps the initial weights exactly, so they were loaded
    ft = _config(tmp_path, "ft", f", lr: 0.0, init_from: {tmp_path / 'base' / 'model.pt'}")
    assert main(["forecast-train", str(ft), "--no-progress"]) == 0
    ft_sd = read_checkpoint(tmp_path / "ft" / "model.pt")["state_dict"]
    assert all(torch.equal(base_sd[k], ft_sd[k]) for k in base_sd)
    bad = _config(tmp_path, "bad", f", init_from: {tmp_path / 'base' / 'model.pt'}")
    bad.write_text(bad.read_text().replace("hidden: 16", "hidden: 12"))
    capsys.readouterr()
    assert main(["forecast-train", str(bad), "--no-progress"]) == 2
    assert "does not match the config's model" in capsys.readouterr().err
    sel = _config(tmp_path, "sel", ", select: best")
    assert main(["forecast-train", str(sel), "--no-progress"]) == 2
    assert "train.select must be 'ade' or 'ratio'" in capsys.readouterr().err


def test_val_scores_weigh_each_dataset_equally():
    rng = np.random.default_rng(4)
    val = _tracks(6, rng).astype(np.float32)
    val = val - val[:, 7:8]
    src = np.array(["eth_ucy"] * 4 + ["sdd"] * 2)
    cv = np.repeat((val[:, 7] - val[:, 6])[:, None], 12, 1).cumsum(1)
    s = val_scores(cv, val, 8, src)  # constant velocity itself: every ratio is 1
    assert s["eth_ucy_ade_ratio"] == pytest.approx(1.0) and s["sdd_ade_ratio"] == pytest.approx(1.0)
    assert s["ratio"] == pytest.approx(1.0)
    perfect_sdd = cv.copy()
    perfect_sdd[4:] = val[4:, 8:]  # exact on the two SDD windows: ratio = mean(1, 0)
    assert val_scores(perfect_sdd, val, 8, src)["ratio"] == pytest.approx(0.5)


def test_shipped_weights_are_a_small_three_seed_ensemble():
    from safeland.dynamic.forecast.seq2seq import DEFAULT_WEIGHTS

    p = load_predictor()
    assert isinstance(p.model, Seq2SeqEnsemble) and p.info["members"] == 3  # FORECAST_MODEL_CARD.md
    assert DEFAULT_WEIGHTS.stat().st_size < 5e6  # the package ships it: keep it small
    assert read_checkpoint(DEFAULT_WEIGHTS)["extra"]["member_seeds"] == [0, 1, 2]


def test_ensemble_accepts_members_saved_in_the_older_format(tmp_path, capsys):
    """A checkpoint of the older forecast format "safeland-forecast-seq2seq/1", written before a model key
    existed (here neighbour_history), is read safely (weights_only=True) and converted on reading: it predicts
    as before and is the same model as a new checkpoint of the same network to forecast-ensemble."""
    cfg = _config(tmp_path, "run")
    for seed in (0, 1):
        assert main(["forecast-train", str(cfg), "--no-progress", "--seed", str(seed), "--out",
                     str(tmp_path / f"s{seed}")]) == 0
    new = read_checkpoint(tmp_path / "s0" / "model.pt")
    x = new["extra"]
    model = {k: v for k, v in new["spec"]["kwargs"].items() if k != "neighbour_history"}
    config = {("out" if k == "out_dir" else k): v for k, v in new["config"].items() if k != "task"}
    old = {"format": "safeland-forecast-seq2seq/1", "model": model, "obs_len": x["obs_len"],
           "pred_len": x["pred_len"], "fps": 2.5, "units": "metres", "state_dict": new["state_dict"],
           "epoch": x["epoch"], "config": config, "sigma_m": x["sigma_m"],
           "sigma_m_by_speed": x["sigma_m_by_speed"], "sigma_speed_edges_m": x["sigma_speed_edges_m"]}
    legacy = tmp_path / "legacy.pt"
    torch.save(old, legacy)
    up = read_checkpoint(legacy)
    assert up["spec"] == new["spec"] and up["config"]["task"] == "forecast" and up["config"]["out_dir"]
    obs = _tracks(4, np.random.default_rng(3), 8)
    a, b = load_predictor(legacy).predict(obs), load_predictor(tmp_path / "s0" / "model.pt").predict(obs)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.sigma, b.sigma)
    assert main(["forecast-ensemble", str(legacy), str(tmp_path / "s1" / "model.pt"),
                 "--out", str(tmp_path / "ens.pt")]) == 0
