"""Trajectory forecasting: readers, windows, CV, history padding, seq2seq learning, checkpoints, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from safeland.cli import main
from safeland.errors import SafelandError
from safeland.dynamic.forecast import data as fdata
from safeland.dynamic.forecast.predictors import ConstantVelocity, ade_fde, extrapolate_history, residual_sigma


# ---------------------------------------------------------------- constant velocity, padding, metrics
def test_cv_exact_on_straight_lines():
    rng = np.random.default_rng(0)
    start, vel = rng.normal(size=(5, 2)) * 10, rng.normal(size=(5, 2))
    t = np.arange(20, dtype=np.float64)[None, :, None]
    tracks = start[:, None, :] + t * vel[:, None, :]
    fc = ConstantVelocity(12).predict(tracks[:, :8])
    assert fc.mean.shape == (5, 12, 2)
    np.testing.assert_allclose(fc.mean, tracks[:, 8:], atol=1e-9)
    a, f = ade_fde(fc.mean, tracks[:, 8:])
    assert a.max() < 1e-9 and f.max() < 1e-9


def test_cv_uses_last_step_and_ade_fde_by_hand():
    obs = np.array([[[0.0, 0.0], [5.0, 5.0], [6.0, 5.0]]])  # last step is +1 in x
    fc = ConstantVelocity(2).predict(obs)
    np.testing.assert_allclose(fc.mean[0], [[7.0, 5.0], [8.0, 5.0]])
    truth = np.array([[[7.0, 8.0], [8.0, 9.0]]])  # errors 3 and 4
    a, f = ade_fde(fc.mean, truth)
    assert a[0] == pytest.approx(3.5) and f[0] == pytest.approx(4.0)
    # isotropic sigma: sqrt(mean |e|^2 / 2) per step
    np.testing.assert_allclose(residual_sigma(fc.mean, truth), [3 / np.sqrt(2), 4 / np.sqrt(2)])


def test_short_history_extrapolated_backwards_at_average_velocity():
    h = np.array([[10.0, 0.0], [11.0, 1.0], [13.0, 1.0]])  # average velocity (1.5, 0.5) per step
    out = extrapolate_history(h, 6)
    np.testing.assert_allclose(out, [[5.5, -1.5], [7.0, -1.0], [8.5, -0.5], [10, 0], [11, 1], [13, 1]])
    np.testing.assert_allclose(extrapolate_history(h[:1], 3), [[10, 0]] * 3)  # one point: standing still
    np.testing.assert_allclose(extrapolate_history(np.arange(20.0).reshape(10, 2), 4), np.arange(12, 20.0).reshape(4, 2))
    with pytest.raises(SafelandError):
        extrapolate_history(np.zeros((0, 2)), 4)


def test_cv_rejects_bad_shapes():
    with pytest.raises(SafelandError, match="at least 2"):
        ConstantVelocity(3).predict(np.zeros((4, 1, 2)))
    with pytest.raises(SafelandError, match="NaN"):
        ConstantVelocity(3).predict(np.full((1, 4, 2), np.nan))


# ---------------------------------------------------------------- windows and readers (synthetic files)
def test_windows_need_consecutive_frames(tmp_path):
    p = tmp_path / "s.txt"
    rows = [(f * 10, 1, f, 0) for f in range(25)]  # 25 consecutive samples -> 25 - 20 + 1 windows
    rows += [(f * 10, 2, 0, f) for f in list(range(12)) + list(range(13, 25))]  # a gap: runs of 12 and 12
    p.write_text("".join(f"{a}\t{b}\t{c}\t{d}\n" for a, b, c, d in rows))
    ts = fdata.read_eth_ucy(p)
    assert len(ts) == 49 and ts.n_tracks == 2 and ts.unit == "m"
    w = fdata.windows(ts, 8, 12)
    assert w.shape == (6, 20, 2)
    np.testing.assert_allclose(w[0, :, 0], np.arange(20))
    assert fdata.windows(ts, 4, 8).shape == (14 + 1 + 1, 12, 2)  # track 1: 14, track 2: 1 + 1
    rows = fdata.window_rows(ts, 8, 12)  # which samples: when and whose each window is
    np.testing.assert_array_equal(ts.xy[rows], w)
    assert (ts.track[rows] == ts.track[rows[:, :1]]).all() and (np.diff(ts.frame[rows], axis=1) == 10).all()
    np.testing.assert_array_equal(ts.frame[rows[:, 7]], [70, 80, 90, 100, 110, 120])  # last observed frames


def test_readers_report_file_and_line(tmp_path):
    eth = tmp_path / "bad.txt"
    eth.write_text("0\t1\t1.0\t2.0\n10\t1\tx\t2.0\n")
    with pytest.raises(SafelandError, match=r"bad\.txt:2"):
        fdata.read_eth_ucy(eth)
    empty = tmp_path / "empty.txt"
    empty.write_text("\n\n")
    for reader in (fdata.read_eth_ucy, fdata.read_sdd, fdata.read_mot_tracks):
        with pytest.raises(SafelandError, match="empty.txt: contains no"):
            reader(empty)
    sdd = tmp_path / "annotations.txt"
    sdd.write_text('1 0 0 10 10 0 0 0 0 "Biker"\n1 0 0 10 10\n')
    with pytest.raises(SafelandError, match=r"annotations\.txt:2"):
        fdata.read_sdd(sdd)
    mot = tmp_path / "gt.txt"
    mot.write_text("1,1,10,10,5,5,1,1,1\n2,1,ten,10,5,5,1,1,1\n")
    with pytest.raises(SafelandError, match=r"gt\.txt:2"):
        fdata.read_mot_tracks(mot)
    with pytest.raises(SafelandError, match="no such"):
        fdata.read_eth_ucy(tmp_path / "missing.txt")


def test_sdd_subsampling_centres_and_lost(tmp_path):
    lines = []
    for f in range(0, 60):
        lost = 1 if f == 24 else 0
        lines.append(f'7 {f} 100 {f + 10} 120 {f} {lost} 0 0 "Pedestrian"')
        lines.append(f'8 0 0 2 2 {f} 0 0 0 "Car"')
    p = tmp_path / "annotations.txt"
    p.write_text("\n".join(lines) + "\n")
    ts = fdata.read_sdd(p, gsd_m=0.05)
    # frames 0, 12, 24, 36, 48 kept; frame 24 of track 7 is lost -> 4 + 5 rows
    assert len(ts) == 9 and ts.frame_step == 12 and ts.unit == "px" and ts.m_per_unit == 0.05
    t7 = ts.track == 7
    np.testing.assert_array_equal(ts.frame[t7], [0, 12, 36, 48])
    np.testing.assert_allclose(ts.xy[t7], [[5, 110], [17, 110], [41, 110], [53, 110]])  # box centres
    assert len(fdata.read_sdd(p, labels=("Car",))) == 5
    assert list(fdata.read_sdd(p, phase=1).frame[:1]) == [1]


def test_mot_reader_centres_and_step(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("".join(f"{f},3,{f},20,10,40,1,1,1\n" for f in range(1, 11)) + "5,4,0,0,2,2,0,1,1\n")
    ts = fdata.read_mot_tracks(p, frame_step=3)
    np.testing.assert_array_equal(ts.frame, [1, 4, 7, 10])
    np.testing.assert_allclose(ts.xy, [[6, 40], [9, 40], [12, 40], [15, 40]])
    det = tmp_path / "det.txt"
    det.write_text("1,-1,0,0,5,5,0.9,-1,-1,-1\n")
    with pytest.raises(SafelandError, match="detection"):
        fdata.read_mot_tracks(det)


@pytest.mark.parametrize("reader,good,bad,match", [
    ("eth_ucy", "0 1 1.0 2.0\n10 1 1.5 2.0\n", "12.5 1 1.0 2.0", "frame number must be a whole number"),
    ("eth_ucy", "0 1 1.0 2.0\n10 1 1.5 2.0\n", "-10 1 1.0 2.0", "frame number must be a whole number"),
    ("eth_ucy", "0 1 1.0 2.0\n10 1 1.5 2.0\n", "1e12 1 1.0 2.0", "frame number must be a whole number"),
    ("eth_ucy", "0 1 1.0 2.0\n10 1 1.5 2.0\n", "10 1 1.6 2.0", "agent 1 appears again in frame 10"),
    ("eth_ucy", "0 1 1.0 2.0\n10 1 1.5 2.0\n", "20 1.5 1.6 2.0", "agent id must be a whole number"),
    ("sdd", '1 0 0 10 10 0 0 0 0 "Biker"\n1 0 0 10 10 12 0 0 0 "Biker"\n', '1 0 0 10 10 -12 0 0 0 "Biker"',
     "frame number must be a whole number"),
    ("sdd", '1 0 0 10 10 0 0 0 0 "Biker"\n1 0 0 10 10 12 0 0 0 "Biker"\n', '1 2 0 10 10 12 0 0 0 "Biker"',
     "agent 1 appears again in frame 12"),
    ("mot", "1,1,10,10,5,5,1\n2,1,10,10,5,5,1\n", "2,1,11,10,5,5,1", "id 1 appears again in frame 2"),
    ("mot", "1,1,10,10,5,5,1\n2,1,10,10,5,5,1\n", "2.5,1,11,10,5,5,1", "frame number must be a whole number"),
    ("mot", "1,1,10,10,5,5,1\n2,1,10,10,5,5,1\n", "3,-2,11,10,5,5,1", "track id -2 is negative"),
])
def test_readers_refuse_bad_frame_numbers_and_duplicate_rows(tmp_path, reader, good, bad, match):
    """Issue 19: negative, fractional or huge frame numbers and duplicate rows were taken silently."""
    p = tmp_path / "tracks.txt"
    p.write_text(good + bad + "\n")
    read = {"eth_ucy": fdata.read_eth_ucy, "sdd": lambda q: fdata.read_sdd(q, subsample=12),
            "mot": fdata.read_mot_tracks}[reader]
    with pytest.raises(SafelandError, match=rf"tracks\.txt:3: .*{match}"):
        read(p)


def test_forecast_eval_on_a_mot_file_with_a_far_frame(tmp_path, capsys):
    """One row at frame 100000000 costs one row: the windows come from the 30 real frames."""
    p = tmp_path / "gt.txt"
    p.write_text("".join(f"{f},3,{2 * f},20,10,40,1\n" for f in range(1, 31)) + "100000000,4,0,0,2,2,1\n")
    ts = fdata.read_mot_tracks(p)
    assert len(ts) == 31 and ts.frame.max() == 100_000_000
    js = tmp_path / "m.json"
    assert main(["forecast-eval", "--dataset", "mot", "--root", str(p), "--obs", "8", "--pred", "12",
                 "--json", str(js)]) == 0, capsys.readouterr().err
    assert json.loads(js.read_text())


# ---------------------------------------------------------------- real shared data
def test_eth_ucy_reader_and_cv_reproduce_published(shared_data):
    root = shared_data / "trajectories" / "eth_ucy"
    ts = fdata.read_eth_ucy(root / "zara1" / "test" / "crowds_zara01.txt")
    assert len(ts) == 5153 and ts.n_tracks == 148 and ts.frame_step == 10 and ts.unit == "m"
    assert 0.0 <= ts.xy[:, 0].min() + 0.2 and ts.xy[:, 0].max() < 16  # metres across the zara square
    published = {"eth": (1.08, 2.28), "hotel": (0.32, 0.61), "univ": (0.52, 1.17), "zara1": (0.43, 0.95),
                 "zara2": (0.32, 0.72)}
    for scene, (ade, fde) in published.items():
        d = fdata.load_windows("eth_ucy", root, 8, 12, scene=scene)
        a, f = ade_fde(ConstantVelocity(12).predict(d["windows"][:, :8]).mean, d["windows"][:, 8:])
        assert a.mean() == pytest.approx(ade, abs=0.01), scene
        assert f.mean() == pytest.approx(fde, abs=0.01), scene


def test_leave_two_out_split_drops_the_second_scene(tmp_path):
    from safeland.training.forecast import build_windows
    from safeland.training.config import load_config

    rng = np.random.default_rng(4)
    for split in ("train", "val"):
        d = tmp_path / "eth_ucy" / "hotel" / split
        d.mkdir(parents=True)
        for name in ("biwi_eth", "students001", "students003", "uni_examples"):
            tracks = _curved_tracks(3, rng, 20)
            rows = [f"{t * 10}\t{i}\t{x:.4f}\t{y:.4f}\n" for i in range(3) for t, (x, y) in enumerate(tracks[i])]
            (d / f"{name}_{split}.txt").write_text("".join(rows))
    root = tmp_path / "eth_ucy"
    names = [f.name for f in fdata.eth_ucy_files(root, "hotel", "train", exclude_scene="univ")]
    assert names == ["biwi_eth_train.txt", "uni_examples_train.txt"]  # uni_examples belongs to no test scene
    assert len(fdata.eth_ucy_files(root, "hotel", "val", exclude_scene="eth")) == 3
    for bad in ("hotel", "mars"):
        with pytest.raises(SafelandError, match="exclude_scene"):
            fdata.eth_ucy_files(root, "hotel", "train", exclude_scene=bad)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"task: forecast\nout_dir: {tmp_path / 'run'}\ndata:\n  eth_ucy: {{root: {root}, scene: hotel}}\n")
    full = build_windows(load_config(cfg))["counts"]
    cut = build_windows(load_config(cfg, ["data.eth_ucy.exclude_scene=univ"]))["counts"]
    assert cut["eth_ucy_train"] == full["eth_ucy_train"] // 2 and cut["eth_ucy_val"] == full["eth_ucy_val"] // 2
    with pytest.raises(SafelandError, match="exclude_scene needs"):
        build_windows(load_config(cfg, ["data.eth_ucy.scene=all", "data.eth_ucy.exclude_scene=univ"]))


def test_sdd_reader_on_shared_video(shared_data):
    root = shared_data / "trajectories" / "sdd"
    scales = fdata.read_sdd_scales(root / "estimated_scales.yaml")
    assert scales["quad/video3"] == pytest.approx(0.044396842)  # value in the yaml file
    p = root / "quad" / "video3" / "annotations.txt"
    raw = np.loadtxt(p, usecols=range(9), dtype=np.int64)
    ts = fdata.read_sdd(p, gsd_m=scales["quad/video3"])
    keep = (raw[:, 6] == 0) & (raw[:, 5] % 12 == 0)
    assert len(ts) == keep.sum() > 0
    assert np.all(ts.frame % 12 == 0)
    # the lost rows are gone: no kept (track, frame) pair is lost in the raw file
    lost = {(t, f) for t, f in raw[raw[:, 6] == 1][:, [0, 5]]}
    assert not any((t, f) in lost for t, f in zip(ts.track, ts.frame))
    np.testing.assert_allclose(ts.xy[0], 0.5 * (raw[keep][0, 1:3] + raw[keep][0, 3:5]))
    d = fdata.load_windows("sdd", root, 8, 12, scene="quad/video3")
    assert d["unit"] == "px" and np.all(d["m_per_unit"] == scales["quad/video3"])


def test_mot_reader_on_shared_gt(shared_data):
    p = shared_data / "tracking" / "mot15_tud" / "TUD-Campus" / "gt" / "gt.txt"
    if not p.is_file():
        pytest.skip(f"{p} not present")
    ts = fdata.read_mot_tracks(p)
    assert ts.n_tracks > 5 and ts.unit == "px" and ts.m_per_unit is None


# ---------------------------------------------------------------- seq2seq (small, fast)
def _curved_tracks(n, rng, steps=20):
    """Circular arcs: speed 0.3-0.6 m/step, turn rate +-0.08..0.16 rad/step, random start heading."""
    speed = rng.uniform(0.3, 0.6, n)
    turn = rng.uniform(0.08, 0.16, n) * rng.choice([-1, 1], n)
    head0 = rng.uniform(0, 2 * np.pi, n)
    heading = head0[:, None] + turn[:, None] * np.arange(steps)[None]
    v = np.stack([np.cos(heading), np.sin(heading)], -1) * speed[:, None, None]
    return np.cumsum(v, axis=1) + rng.normal(size=(n, 1, 2)) * 5


ITERS = 80


def test_seq2seq_learns_curves_and_beats_cv(one_thread):
    import torch

    from safeland.models.seq2seq import build_model

    from safeland.dynamic.forecast.seq2seq import Seq2SeqPredictor

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    obs, pred = 6, 6
    tr = _curved_tracks(128, rng, obs + pred)
    te = _curved_tracks(64, rng, obs + pred)
    model = build_model({"hidden": 24, "embed": 12, "dropout": 0.0})
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    x = torch.from_numpy((tr - tr[:, obs - 1:obs]).astype(np.float32))
    first = None
    for _ in range(ITERS):
        loss = torch.mean((model(x[:, :obs], pred, x[:, obs:], teacher_forcing=0.1) - x[:, obs:]) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
        first = first if first is not None else loss.item()
    assert loss.item() < 0.2 * first  # it fits the training set
    p = Seq2SeqPredictor(model, obs, pred, sigma_m=np.full(pred, 0.1))
    fc = p.predict(te[:, :obs])
    ade_s, _ = ade_fde(fc.mean, te[:, obs:])
    ade_cv, _ = ade_fde(ConstantVelocity(pred).predict(te[:, :obs]).mean, te[:, obs:])
    assert ade_s.mean() < 0.6 * ade_cv.mean()  # constant velocity cannot turn
    assert fc.sigma.shape == (pred,)
    # unit handling: the same tracks in centimetres (0.01 m per unit) give the same forecast in cm
    fc_cm = p.predict(te[:, :obs] * 100, gsd_m=0.01)
    np.testing.assert_allclose(fc_cm.mean / 100, fc.mean, atol=1e-4)
    np.testing.assert_allclose(fc_cm.sigma, fc.sigma * 100)
    # short histories are padded backwards
    fc_h = p.predict_histories([te[0, :2], te[1, :obs]])
    assert fc_h.mean.shape == (2, pred, 2)
    np.testing.assert_allclose(fc_h.mean[1], fc.mean[1], atol=1e-6)
    short = te[:1, obs - 3:obs]  # 3 of the 6 observed steps: predict pads them like extrapolate_history
    np.testing.assert_allclose(p.predict(short).mean, p.predict(extrapolate_history(short[0], obs)[None]).mean,
                               atol=1e-6)
    with pytest.raises(SafelandError, match="trained for"):
        p.predict(te[:, :obs], pred_len=pred + 1)


def test_untrained_seq2seq_is_constant_velocity(one_thread):
    from safeland.models.seq2seq import build_model
    from safeland.dynamic.forecast.seq2seq import Seq2SeqPredictor

    rng = np.random.default_rng(1)
    tr = _curved_tracks(8, rng, 20)
    p = Seq2SeqPredictor(build_model({"hidden": 16, "embed": 8}), 8, 12)
    np.testing.assert_allclose(p.predict(tr[:, :8]).mean, ConstantVelocity(12).predict(tr[:, :8]).mean, atol=1e-5)


def test_heading_frame_model_is_rotation_invariant_and_round_trips(tmp_path, one_thread):
    import torch

    from safeland.models.seq2seq import build_model, rotate

    from safeland.dynamic.forecast.seq2seq import load_predictor
    from safeland.models import save_checkpoint

    torch.manual_seed(0)
    model = build_model({"hidden": 16, "embed": 8, "heading_frame": True}).eval()
    torch.nn.init.normal_(model.head.weight, std=0.5)  # a non-trivial model (zero head = constant velocity)
    obs = torch.from_numpy(_curved_tracks(16, np.random.default_rng(4), 8).astype(np.float32))
    obs = obs - obs[:, -1:]
    angle = torch.full((16,), 0.7)
    with torch.no_grad():
        turned = model(rotate(obs, angle), 12)
        np.testing.assert_allclose(turned.numpy(), rotate(model(obs, 12), angle).numpy(), atol=1e-4)
        plain = build_model({"hidden": 16, "embed": 8})
        plain.load_state_dict(model.state_dict())
        assert not torch.allclose(plain(obs, 12), model(obs, 12))  # the option changes the prediction
        standing = model(torch.zeros(1, 8, 2), 12)  # no direction of travel: no NaN, stays finite
    assert torch.isfinite(standing).all()
    save_checkpoint(tmp_path / "m.pt", model, extra={"obs_len": 8, "pred_len": 12})  # the one format
    p = load_predictor(tmp_path / "m.pt")
    assert p.model.heading_frame
    np.testing.assert_allclose(p.predict(obs.numpy().astype(np.float64)).mean,
                               model(obs, 12).detach().numpy(), atol=1e-5)


def _tiny_config(tmp_path: Path, epochs: int) -> Path:
    rng = np.random.default_rng(2)
    root = tmp_path / "eth_ucy"
    for scene in fdata.ETH_UCY_SCENES:
        for split, n in (("train", 24), ("val", 6), ("test", 6)):
            d = root / scene / split
            d.mkdir(parents=True)
            tracks = _curved_tracks(n, rng, 20)
            rows = [f"{t * 10}\t{i}\t{x:.4f}\t{y:.4f}\n" for i in range(n) for t, (x, y) in enumerate(tracks[i])]
            (d / f"{scene}_{split}.txt").write_text("".join(rows))
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"task: forecast\nout_dir: {tmp_path / 'run'}\nobs: 8\npred: 12\nmodel: {{hidden: 16, embed: 8}}\n"
                   f"train: {{epochs: {epochs}, batch_size: 32, lr: 0.005}}\n"
                   f"data:\n  eth_ucy: {{root: {root}, scene: eth}}\n")
    return cfg


def test_train_checkpoint_roundtrip_resume_and_cli(tmp_path, capsys, one_thread):
    from safeland.dynamic.forecast.seq2seq import load_predictor
    from safeland.models import read_checkpoint

    cfg = _tiny_config(tmp_path, epochs=2)
    assert main(["forecast-train", str(cfg), "--no-progress", "--epochs", "1"]) == 0
    run = tmp_path / "run"
    last = read_checkpoint(run / "last.pt")  # the one checkpoint reader (weights_only=True)
    assert last["extra"]["epoch"] == 0 and len(last["extra"]["train_state"]["history"]) == 1
    assert last["output_kind"] == "trajectory" and last["spec"]["name"] == "seq2seq-forecast"
    assert main(["train", str(cfg), "--no-progress", "--resume"]) == 0  # `train` dispatches on task: forecast
    last = read_checkpoint(run / "last.pt")
    assert last["extra"]["epoch"] == 1 and [h["epoch"] for h in last["extra"]["train_state"]["history"]] == [0, 1]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["epochs_done"] == 2 and len(summary["sigma_m"]) == 12
    # round trip: the saved model predicts exactly what the checkpoint's weights predict
    p1, p2 = load_predictor(run / "model.pt"), load_predictor(run / "model.pt")
    obs = _curved_tracks(4, np.random.default_rng(3), 8)
    np.testing.assert_array_equal(p1.predict(obs).mean, p2.predict(obs).mean)
    assert np.all(np.diff(p1.sigma_m) > -0.05)  # error grows (roughly) with the horizon
    # a second run into the same folder is refused (the trained model is kept) unless --overwrite
    capsys.readouterr()
    before = (run / "model.pt").read_bytes()
    assert main(["forecast-train", str(cfg), "--no-progress", "--epochs", "1"]) == 2
    assert "--overwrite" in capsys.readouterr().err and (run / "model.pt").read_bytes() == before
    assert main(["forecast-train", str(cfg), "--no-progress", "--epochs", "1", "--overwrite"]) == 0
    assert read_checkpoint(run / "last.pt")["extra"]["epoch"] == 0
    capsys.readouterr()
    out_json = tmp_path / "res.json"
    rc = main(["evaluate", "--dataset", "eth_ucy", "--root", str(tmp_path / "eth_ucy"), "--scene", "eth",
               "--model", str(run / "model.pt"), "--json", str(out_json)])
    assert rc == 0
    res = json.loads(out_json.read_text())
    assert res["n"] == 6 and res["ade_m"] == pytest.approx(res["ade"]) and res["fde"] >= 0
    assert json.loads(capsys.readouterr().out)["n"] == 6


def test_forecast_train_set_overrides(tmp_path, capsys, one_thread):
    from safeland.models import read_checkpoint

    cfg = _tiny_config(tmp_path, epochs=1)
    assert main(["forecast-train", str(cfg), "--no-progress", "--set", "model.heading_frame=true",
                 "--set", "train.mirror=true"]) == 0
    ck = read_checkpoint(tmp_path / "run" / "model.pt")
    assert ck["spec"]["kwargs"]["heading_frame"] is True and ck["config"]["train"]["mirror"] is True
    capsys.readouterr()
    assert main(["forecast-train", str(cfg), "--no-progress", "--set", "train.mirorr=true"]) == 2
    err = capsys.readouterr().err
    assert "unknown train key(s) ['mirorr']" in err and len(err.strip().splitlines()) == 1


def test_cli_errors_are_one_line(tmp_path, capsys):
    empty = tmp_path / "eth_ucy" / "eth" / "test"
    empty.mkdir(parents=True)
    (empty / "e.txt").write_text("")
    rc = main(["forecast-eval", "--dataset", "eth_ucy", "--root", str(tmp_path / "eth_ucy"), "--scene", "eth"])
    err = capsys.readouterr().err
    assert rc == 2 and "e.txt: contains no trajectory rows" in err and "Traceback" not in err
    assert main(["forecast-eval", "--dataset", "eth_ucy", "--root", str(tmp_path), "--scene", "mars"]) == 2
    assert "unknown ETH/UCY scene" in capsys.readouterr().err
    assert main(["forecast-eval", "--dataset", "eth_ucy", "--root", str(tmp_path / "eth_ucy"), "--scene", "eth",
                 "--model", str(tmp_path / "nope.pt")]) == 2
    assert main(["forecast-train", str(tmp_path / "none.yaml")]) == 2
    typo = tmp_path / "typo.yaml"
    typo.write_text("task: forecast\nout_dir: x\ntrain: {epochz: 3}\ndata: {eth_ucy: {root: x, scene: eth}}\n")
    assert main(["forecast-train", str(typo)]) == 2
    assert "unknown train key(s) ['epochz']" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    from safeland.dynamic.forecast.seq2seq import load_predictor
    with pytest.raises(SafelandError, match="bad.pt"):
        load_predictor(bad)


def test_mot_seq2seq_needs_scale(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("".join(f"{f},1,{f * 3},10,4,8,1,1,1\n" for f in range(1, 30)))
    assert main(["forecast-eval", "--dataset", "mot", "--root", str(p), "--obs", "8", "--pred", "12"]) == 0
    from safeland.dynamic.forecast.evaluate import evaluate
    res = evaluate("mot", p, model="cv", obs=8, pred=12, gsd_m=0.5)
    assert res["n"] == 29 - 20 + 1 and res["ade"] == pytest.approx(0.0, abs=1e-9) and "ade_m" in res


def test_shipped_weights_load_and_behave(one_thread):
    from safeland.dynamic.forecast.seq2seq import DEFAULT_WEIGHTS, load_predictor

    assert DEFAULT_WEIGHTS.is_file(), "the default seq2seq weights must ship with the package"
    p = load_predictor()
    assert (p.obs_len, p.pred_len) == (8, 12)
    assert p.sigma_m.shape == (12,) and np.all(np.diff(p.sigma_m) > 0)  # uncertainty grows with the horizon
    walk = np.arange(8.0)[None, :, None] * np.array([0.48, 0.0])  # 1.2 m/s at 2.5 fps, along x
    fc = p.predict(walk)
    truth_end = np.array([0.48 * 19, 0.0])
    assert np.linalg.norm(fc.mean[0, -1] - truth_end) < 0.6  # keeps walking straight, roughly at speed
    assert abs(fc.mean[0, -1, 1]) < 0.3
    still = load_predictor(standing_m_s=0).predict(np.zeros((1, 8, 2)) + 3.0)
    assert np.abs(still.mean - 3.0).max() < 0.1  # a standing person stays put (the network alone)
    # pixels at 0.04 m/px: the same walk in pixels gives the same forecast in pixels
    fc_px = p.predict(walk / 0.04, gsd_m=0.04)
    np.testing.assert_allclose(fc_px.mean * 0.04, fc.mean, atol=1e-4)


def test_standing_tracks_get_the_constant_velocity_forecast(one_thread):
    from safeland.dynamic.forecast.seq2seq import STANDING_M_S, load_predictor

    gated, network = load_predictor(), load_predictor(standing_m_s=0)
    assert gated.standing_m_s == STANDING_M_S > 0
    rng = np.random.default_rng(0)
    shuffle = np.cumsum(rng.normal(0, 0.05, (3, 8, 2)), axis=1)  # someone shifting on the spot...
    shuffle[:, -1] = shuffle[:, -2] + [0.01, 0.0]  # ... last step 1 cm in 0.4 s: 0.025 m/s
    walk = np.arange(8.0)[None, :, None] * np.array([0.48, 0.0])
    np.testing.assert_allclose(gated.predict(shuffle).mean, ConstantVelocity(12).predict(shuffle).mean)
    assert not np.allclose(network.predict(shuffle).mean, gated.predict(shuffle).mean)
    np.testing.assert_array_equal(gated.predict(walk).mean, network.predict(walk).mean)  # walkers: the network
    px = gated.predict(shuffle / 0.04, gsd_m=0.04).mean * 0.04  # the threshold is in metres, not units
    np.testing.assert_allclose(px, gated.predict(shuffle).mean, atol=1e-9)
    with pytest.raises(SafelandError, match="standing_m_s"):
        load_predictor(standing_m_s=-1)


def test_shipped_seq2seq_beats_cv_on_sdd_test_videos(shared_data, one_thread):
    """Held-out SDD test videos (never trained on): the shipped model must beat CV there (docs/forecast.md)."""
    from safeland.dynamic.forecast.evaluate import evaluate

    root = shared_data / "trajectories" / "sdd"
    cv = evaluate("sdd", root, model="cv", scene="test")
    s2s = evaluate("sdd", root, model="seq2seq", scene="test")
    assert cv["n"] == s2s["n"] == 1591
    assert s2s["ade"] <= 0.97 * cv["ade"] and s2s["fde"] <= 0.97 * cv["fde"]
    assert s2s["ade_m"] < s2s["ade"]  # metres are ~0.04 of a pixel here


def test_forecast_config_base_out_and_dropped_section(tmp_path, capsys):
    """Forecast configs go through the one loader (`safeland.training.config.load_config`): `base:` and `--set` as for
    every config; `--out` stands in for a missing `out_dir`; a null data section drops the base's."""
    from safeland.cli import main
    from safeland.training.config import load_config

    base = tmp_path / "base.yaml"
    base.write_text("task: forecast\nout_dir: runs/base\nmodel: {hidden: 32}\ntrain: {epochs: 3}\n"
                    "data:\n  eth_ucy: {root: E, scene: hotel}\n  sdd: {root: S}\n")
    child = tmp_path / "child.yaml"
    child.write_text("base: base.yaml\ntrain: {lr: 0.01}\ndata: {sdd: null}\n")
    cfg = load_config(child)
    assert cfg["task"] == "forecast" and cfg["out_dir"] == "runs/base" and cfg["model"]["hidden"] == 32
    assert cfg["train"]["epochs"] == 3 and cfg["train"]["lr"] == 0.01
    assert cfg["data"] == {"eth_ucy": {"root": "E", "scene": "hotel"}}
    assert load_config(child, ["train.epochs=5", f"out_dir={tmp_path / 'r'}"])["out_dir"] == str(tmp_path / "r")
    assert load_config(child, ["train.epochs=5"])["train"]["epochs"] == 5

    no_out = tmp_path / "no_out.yaml"
    no_out.write_text("task: forecast\ndata:\n  eth_ucy: {root: E}\n")
    with pytest.raises(SafelandError, match="missing 'out_dir'.*pass `out_dir`"):
        load_config(no_out)
    assert load_config(no_out, ["out_dir=runs/x"])["out_dir"] == "runs/x"
    # the CLI's --out reaches the check (it used to be applied after it): the next error is about the data
    assert main(["train", str(no_out), "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "missing 'out_dir'" not in err and "E" in err
    assert not (tmp_path / "run").exists()
    # the older key is named, not silently ignored; forecast-train (task: forecast by default) says the same
    old = tmp_path / "old.yaml"
    old.write_text("out: runs/o\ndata:\n  eth_ucy: {root: E}\n")
    assert main(["forecast-train", str(old), "--no-progress"]) == 2
    assert "'out' is now 'out_dir'" in capsys.readouterr().err


class _NotAWeight:  # what a hostile checkpoint could carry: any pickled object runs code on an unsafe load
    pass


def test_forecasters_use_the_one_checkpoint_format_read_safely(tmp_path):
    """The shipped forecaster is an ordinary safeland checkpoint (weights_only=True loads it, `load_model`
    rebuilds it like any model); every forecast read goes through that reader, so a file carrying pickled
    objects is refused, also in the older forecast format; a safety checkpoint is not taken for a forecaster."""
    import torch

    from safeland.models.seq2seq import Seq2SeqEnsemble

    from safeland.dynamic.forecast.seq2seq import DEFAULT_WEIGHTS, load_predictor
    from safeland.models import load_model
    from tiny import write_tiny_checkpoint

    raw = torch.load(DEFAULT_WEIGHTS, map_location="cpu", weights_only=True)
    assert raw["format"] == "safeland-checkpoint" and raw["output_kind"] == "trajectory"
    assert raw["spec"]["name"] == "seq2seq-forecast-ensemble" and raw["extra"]["pred_len"] == 12
    model, ck = load_model(DEFAULT_WEIGHTS, return_checkpoint=True)
    assert isinstance(model, Seq2SeqEnsemble) and len(model.members) == 3 and ck["label_scale"] is None
    hostile = tmp_path / "hostile.pt"
    torch.save({"format": "safeland-forecast-seq2seq/1", "model": {}, "payload": _NotAWeight()}, hostile)
    with pytest.raises(SafelandError, match="hostile.pt: holds objects other than tensors"):
        load_predictor(hostile)
    safety = write_tiny_checkpoint(tmp_path / "safety.pt", 64)
    with pytest.raises(SafelandError, match="not a trajectory forecaster"):
        load_predictor(safety)


def test_evaluate_dispatches_on_the_dataset_and_refuses_foreign_options(tmp_path, capsys):
    """`safeland evaluate` scores a forecaster on trajectory data (forecast-eval is its alias, same JSON) and
    refuses an option the chosen kind of evaluation would ignore."""
    root = tmp_path / "eth_ucy"
    d = root / "eth" / "test"
    d.mkdir(parents=True)
    tracks = _curved_tracks(5, np.random.default_rng(1), 20)
    (d / "eth_test.txt").write_text("".join(f"{t * 10}\t{i}\t{x:.4f}\t{y:.4f}\n" for i in range(5)
                                            for t, (x, y) in enumerate(tracks[i])))
    args = ["--dataset", "eth_ucy", "--root", str(root), "--scene", "eth", "--model", "cv"]
    assert main(["evaluate", *args]) == 0
    unified = json.loads(capsys.readouterr().out)
    assert main(["forecast-eval", *args]) == 0
    assert json.loads(capsys.readouterr().out) == unified and unified["n"] > 0
    assert main(["evaluate", *args, "--haze", "0.5"]) == 2
    assert "--haze does not apply to trajectory data" in capsys.readouterr().err
    assert main(["evaluate", "--dataset", "aeroscapes", "--root", str(tmp_path), "--scene", "eth"]) == 2
    assert "--scene does not apply to an image dataset" in capsys.readouterr().err


def test_evaluate_refuses_a_forecaster_on_an_image_dataset(aeroscapes_root, capsys):
    """A forecaster checkpoint given for a safety evaluation is named as such (it used to fail later, asking
    for depth as if it were a DFI model)."""
    from safeland.dynamic.forecast.seq2seq import DEFAULT_WEIGHTS

    assert main(["evaluate", "--model", str(DEFAULT_WEIGHTS), "--dataset", "aeroscapes", "--root",
                 str(aeroscapes_root), "--max-images", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "is a trajectory forecaster" in err and "--dataset eth_ucy, sdd or mot" in err
