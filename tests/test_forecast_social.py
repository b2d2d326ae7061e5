"""Social context for the seq2seq forecaster: neighbour states from the data, the network's social input,
its rotation invariance, and the predictor's conversion of absolute neighbour states."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.dynamic.forecast import data as fdata


def _trackset(rows):
    """rows: (frame, track, x, y) -> TrackSet in metres with frame step 10."""
    a = np.asarray(rows, dtype=np.float64)
    return fdata.TrackSet(frame=a[:, 0].astype(np.int64), track=a[:, 1].astype(np.int64), xy=a[:, 2:4],
                          frame_step=10, unit="m", m_per_unit=1.0, source="test")


def test_neighbour_states_by_hand():
    # agent 1 walks +x; agent 2 stands 3 m away; agent 3 appears at frame 20 only, 1 m away
    rows = [(f, 1, f / 10, 0.0) for f in range(0, 50, 10)]
    rows += [(f, 2, 0.0, 3.0) for f in range(0, 50, 10)]
    rows += [(20, 3, 3.0, 0.0)]
    ts = _trackset(rows)
    nb = fdata.neighbour_states(ts, np.array([20, 40, 20]), np.array([1, 1, 3]), k=3)
    assert nb.shape == (3, 3, 4)
    # at frame 20 agent 1 is at (2, 0): agent 3 (1 m, no previous sample -> velocity 0) before agent 2
    np.testing.assert_allclose(nb[0, 0], [3.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(nb[0, 1], [0.0, 3.0, 0.0, 0.0])
    assert np.isnan(nb[0, 2]).all()  # only two others present
    # at frame 40 only agent 2 is there
    np.testing.assert_allclose(nb[1, 0], [0.0, 3.0, 0.0, 0.0])
    assert np.isnan(nb[1, 1:]).all()
    # agent 3's neighbours: agent 1 (moving +1 m per step) nearest, then agent 2
    np.testing.assert_allclose(nb[2, 0], [2.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(nb[2, 1], [0.0, 3.0, 0.0, 0.0])


def test_windows_return_the_neighbours_of_each_last_observed_step():
    rows = [(f, 1, f / 10, 0.0) for f in range(0, 200, 10)]
    rows += [(f, 2, f / 10, 2.0) for f in range(0, 200, 10)]
    ts = _trackset(rows)
    w, nb = fdata.windows(ts, 8, 12, neighbours=2)
    assert w.shape == (2, 20, 2) and nb.shape == (2, 2, 4)
    for i in range(2):
        me = w[i, 7]
        other = 1 - i  # the windows are ordered by track
        np.testing.assert_allclose(nb[i, 0, :2], w[other, 7])
        np.testing.assert_allclose(nb[i, 0, 2:], [1.0, 0.0])
        assert np.linalg.norm(nb[i, 0, :2] - me) == pytest.approx(2.0)
        assert np.isnan(nb[i, 1]).all()
    np.testing.assert_array_equal(fdata.windows(ts, 8, 12), w)  # same windows as without neighbours


def test_neighbour_history_by_hand():
    # agent 1 walks +x by 1 m per step from frame 0; agent 2 walks +y by 0.5 m per step from frame 10
    rows = [(f, 1, f / 10, 0.0) for f in range(0, 50, 10)]
    rows += [(f, 2, 5.0, (f - 10) / 20) for f in range(10, 50, 10)]
    ts = _trackset(rows)
    nb = fdata.neighbour_states(ts, np.array([40, 20]), np.array([2, 2]), k=1, history=3)
    assert nb.shape == (2, 1, 8)
    # agent 1 at frame 40 is at (4, 0), moving 1 m per step for the last three steps
    np.testing.assert_allclose(nb[0, 0], [4.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(fdata.neighbour_states(ts, np.array([40]), np.array([2]), k=1)[0, 0],
                               nb[0, 0, :4])  # history 1 = the first four values
    # agent 1 seen from frame 20 has only two steps of past: the missing one counts as standing
    np.testing.assert_allclose(nb[1, 0], [2.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    me = fdata.neighbour_states(ts, np.array([40]), np.array([1]), k=1, history=3)[0, 0]
    np.testing.assert_allclose(me, [5.0, 1.5, 0.0, 0.5, 0.0, 0.5, 0.0, 0.5])  # agent 2: frames 10-40 seen
    with pytest.raises(SafelandError, match="at least 1"):
        fdata.neighbour_states(ts, np.array([40]), np.array([1]), k=1, history=0)


@pytest.mark.parametrize("rollout,history", [(False, 1), (True, 1), (True, 3)])
def test_social_model_uses_neighbours_and_stays_rotation_invariant(one_thread, rollout, history):
    import torch

    from safeland.models.seq2seq import build_model, rotate, rotate_states

    torch.manual_seed(0)
    model = build_model({"hidden": 16, "embed": 8, "heading_frame": True, "neighbours": 4,
                         "social_rollout": rollout, "neighbour_history": history}).eval()
    torch.nn.init.normal_(model.head.weight, std=0.5)  # non-trivial (a zero head is constant velocity)
    rng = np.random.default_rng(0)
    obs = torch.from_numpy(np.cumsum(rng.normal(0.4, 0.1, (6, 8, 2)), axis=1).astype(np.float32))
    obs = obs - obs[:, -1:]
    nbr = torch.from_numpy(rng.normal(0, 2, (6, 4, 2 + 2 * history)).astype(np.float32))
    nbr[:, 3] = float("nan")  # an absent neighbour
    nbr[0] = float("nan")  # nobody around track 0
    angle = torch.full((6,), 1.1)
    with torch.no_grad():
        base = model(obs, 12, nbr_rel=nbr)
        assert torch.isfinite(base).all()
        turned = model(rotate(obs, angle), 12, nbr_rel=rotate_states(nbr, angle))
        np.testing.assert_allclose(turned.numpy(), rotate(base, angle).numpy(), rtol=1e-5, atol=1e-4)
        alone = model(obs, 12)  # None = nobody around
        np.testing.assert_allclose(alone[0].numpy(), base[0].numpy(), atol=1e-6)
        assert not torch.allclose(alone[1:], base[1:])  # the neighbours change the forecast
        # absent rows are ignored, whatever their position in the list
        np.testing.assert_allclose(model(obs, 12, nbr_rel=nbr[:, [3, 0, 1, 2]]).numpy(), base.numpy(), atol=1e-5)


def test_social_model_learns_what_a_single_track_model_cannot(one_thread):
    """Walkers step sideways, away from a neighbour beside them: only the social model can know which way."""
    import torch

    from safeland.models.seq2seq import build_model

    rng = np.random.default_rng(1)
    n, obs, pred = 256, 8, 4
    side = rng.choice([-1.0, 1.0], n)
    past = np.zeros((n, obs, 2), np.float32)
    past[:, :, 0] = np.arange(-obs + 1, 1) * 0.5  # straight along +x, ending at the origin
    fut = np.zeros((n, pred, 2), np.float32)
    fut[:, :, 0] = np.arange(1, pred + 1) * 0.5
    fut[:, :, 1] = -side[:, None] * 0.3 * np.arange(1, pred + 1)  # away from the neighbour
    nbr = np.full((n, 2, 4), np.nan, np.float32)
    nbr[:, 0] = np.stack([np.zeros(n), side * 1.0, np.zeros(n), np.zeros(n)], 1)
    x, y, nb = map(torch.from_numpy, (past, fut, nbr))
    errors = {}
    for k, rollout in ((0, False), (2, False), (2, True)):
        torch.manual_seed(0)
        model = build_model({"hidden": 16, "embed": 8, "dropout": 0.0, "neighbours": k, "social_rollout": rollout})
        opt = torch.optim.Adam(model.parameters(), lr=1e-2)
        for _ in range(60):
            loss = torch.mean((model(x, pred, nbr_rel=nb) - y) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            errors[k, rollout] = float(torch.linalg.norm(model(x, pred, nbr_rel=nb) - y, dim=-1).mean())
    assert errors[0, False] > 0.5  # without neighbours the best guess is straight on (mean error ~0.75 m)
    assert errors[2, False] < 0.5 * errors[0, False]
    assert errors[2, True] < 0.5 * errors[0, False]


def test_predictor_converts_absolute_neighbours(one_thread):
    import torch

    from safeland.models.seq2seq import build_model

    from safeland.dynamic.forecast.seq2seq import Seq2SeqPredictor, neighbour_input

    torch.manual_seed(0)
    model = build_model({"hidden": 16, "embed": 8, "neighbours": 2}).eval()
    torch.nn.init.normal_(model.head.weight, std=0.5)
    p = Seq2SeqPredictor(model, 8, 12)
    assert p.neighbours == 2
    obs = np.cumsum(np.full((2, 8, 2), 10.0), axis=1)  # pixels
    last = obs[:, -1]
    # three neighbours given far-first in pixels; the two nearest must reach the network, in metres
    nb_px = np.stack([np.concatenate([last[i] + d, [5.0, 0.0]]) for i in range(2) for d in
                      ([90.0, 0.0], [30.0, 0.0], [0.0, 60.0])]).reshape(2, 3, 4)
    rel = neighbour_input(nb_px, last, np.full(2, 0.05), 2)
    np.testing.assert_allclose(rel[0], [[1.5, 0.0, 0.25, 0.0], [0.0, 3.0, 0.25, 0.0]])
    fc = p.predict(obs, gsd_m=0.05, neighbours=nb_px)
    with torch.no_grad():
        want = model(torch.from_numpy(((obs - last[:, None]) * 0.05).astype(np.float32)), 12,
                     nbr_rel=torch.from_numpy(rel.astype(np.float32))).numpy() / 0.05 + last[:, None]
    np.testing.assert_allclose(fc.mean, want, atol=1e-3)
    assert not np.allclose(fc.mean, p.predict(obs, gsd_m=0.05).mean)
    with pytest.raises(SafelandError, match=r"neighbours must be \(N=2, K, 4\)"):
        p.predict(obs, gsd_m=0.05, neighbours=np.zeros((2, 3)))


def test_predictor_with_neighbour_history(one_thread):
    """A model reading 3 displacements per neighbour needs them (clear error otherwise); a history-1 model
    ignores extra columns."""
    import torch

    from safeland.models.seq2seq import build_model

    from safeland.dynamic.forecast.seq2seq import Seq2SeqPredictor

    torch.manual_seed(0)
    obs = np.cumsum(np.full((2, 8, 2), 0.4), axis=1)
    nb = np.concatenate([obs[:, -1:, :] + [[1.0, 0.5]], np.full((2, 1, 6), 0.3)], axis=-1)  # (2, 1, 8)
    deep = Seq2SeqPredictor(build_model({"hidden": 16, "embed": 8, "neighbours": 2, "neighbour_history": 3}), 8, 12)
    assert deep.neighbour_history == 3 and deep.model.social[0].in_features == 8
    assert deep.predict(obs, neighbours=nb).mean.shape == (2, 12, 2)
    with pytest.raises(SafelandError, match=r"\(N=2, K, 8\).*history=3"):
        deep.predict(obs, neighbours=nb[..., :4])
    flat = Seq2SeqPredictor(build_model({"hidden": 16, "embed": 8, "neighbours": 2}), 8, 12)
    np.testing.assert_allclose(flat.predict(obs, neighbours=nb).mean, flat.predict(obs, neighbours=nb[..., :4]).mean)


@pytest.mark.parametrize("history", [1, 3])
def test_social_config_trains_and_evaluates(tmp_path, capsys, one_thread, history):
    import json

    from safeland.cli import main
    from safeland.dynamic.forecast.seq2seq import load_predictor

    rng = np.random.default_rng(2)
    root = tmp_path / "eth_ucy"
    for scene in fdata.ETH_UCY_SCENES:
        for split in ("train", "val", "test"):
            d = root / scene / split
            d.mkdir(parents=True)
            pos = np.cumsum(rng.normal(0.3, 0.05, (4, 20, 2)), axis=1) + rng.normal(0, 2, (4, 1, 2))
            rows = [f"{t * 10}\t{i}\t{x:.4f}\t{y:.4f}\n" for i in range(4) for t, (x, y) in enumerate(pos[i])]
            (d / f"{scene}_{split}.txt").write_text("".join(rows))
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(f"task: forecast\nout_dir: {tmp_path / 'run'}\nobs: 8\npred: 12\nmodel: {{hidden: 8, embed: 4, neighbours: 3, "
                   f"neighbour_history: {history}, social_rollout: true}}\n"
                   f"train: {{epochs: 1, batch_size: 8}}\ndata:\n  eth_ucy: {{root: {root}, scene: eth}}\n")
    assert main(["forecast-train", str(cfg), "--no-progress"]) == 0
    p = load_predictor(tmp_path / "run" / "model.pt")
    assert p.neighbours == 3 and p.neighbour_history == history  # the checkpoint keeps the setting
    out = tmp_path / "eval.json"
    capsys.readouterr()
    assert main(["forecast-eval", "--dataset", "eth_ucy", "--root", str(root), "--scene", "eth", "--model",
                 str(tmp_path / "run" / "model.pt"), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["n"] == 4 and np.isfinite(res["ade"]) and res["neighbours"] == 3


def test_neighbours_beyond_the_radius_are_ignored(one_thread):
    import torch

    from safeland.models.seq2seq import build_model

    torch.manual_seed(0)
    model = build_model({"hidden": 16, "embed": 8, "neighbours": 2, "neighbour_radius_m": 3.0}).eval()
    torch.nn.init.normal_(model.head.weight, std=0.5)
    obs = torch.cumsum(torch.full((1, 8, 2), 0.4), dim=1)
    obs = obs - obs[:, -1:]
    near = torch.tensor([[[2.0, 1.0, 0.1, 0.0], [float("nan")] * 4]])
    far = torch.tensor([[[2.0, 1.0, 0.1, 0.0], [4.0, 0.0, 0.0, 0.0]]])  # the second is 4 m away
    with torch.no_grad():
        np.testing.assert_allclose(model(obs, 12, nbr_rel=far).numpy(), model(obs, 12, nbr_rel=near).numpy(),
                                   atol=1e-6)
        assert not torch.allclose(model(obs, 12, nbr_rel=near), model(obs, 12))


def test_augmentation_moves_windows_and_neighbours_together():
    import torch

    from safeland.training.forecast import augment

    rng = np.random.default_rng(0)
    w = torch.from_numpy(rng.normal(0, 1, (5, 20, 2)).astype(np.float32))
    nb = torch.from_numpy(rng.normal(0, 1, (5, 3, 4)).astype(np.float32))
    off = {"rotate": False, "mirror": False, "speed_scale": None}
    for key, value in (("rotate", True), ("mirror", True), ("speed_scale", [0.5, 2.0])):
        w2, nb2 = augment(w, nb, {**off, key: value}, np.random.default_rng(1))
        # the same similarity transform for a window and its neighbours: pairwise geometry is kept up to scale
        ratio = torch.linalg.norm(w2[:, 3], dim=-1) / torch.linalg.norm(w[:, 3], dim=-1)
        np.testing.assert_allclose(torch.linalg.norm(nb2[..., :2], dim=-1).numpy(),
                                   (torch.linalg.norm(nb[..., :2], dim=-1) * ratio[:, None]).numpy(), rtol=1e-4)
        np.testing.assert_allclose(torch.linalg.norm(nb2[..., 2:], dim=-1).numpy(),
                                   (torch.linalg.norm(nb[..., 2:], dim=-1) * ratio[:, None]).numpy(), rtol=1e-4)
        # the angle between a window step and a neighbour's position is kept (mirror flips its sign)
        cross = lambda a, b: a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]  # noqa: E731
        c1, c2 = cross(w[:, 3:4], nb[..., :2]), cross(w2[:, 3:4], nb2[..., :2])
        np.testing.assert_allclose(c2.abs().numpy(), (c1.abs() * ratio[:, None] ** 2).numpy(), rtol=1e-3, atol=1e-5)
        assert not torch.allclose(w2, w)
    scaled, _ = augment(w, None, {**off, "speed_scale": [2.0, 2.0]}, rng)
    np.testing.assert_allclose(scaled.numpy(), 2 * w.numpy())
    with pytest.raises(SafelandError, match="speed_scale"):
        augment(w, None, {**off, "speed_scale": [1.2, 0.8]}, rng)


def test_observation_noise_jitters_only_the_observed_steps():
    import torch

    from safeland.training.forecast import augment

    rng = np.random.default_rng(0)
    w = torch.from_numpy(rng.normal(0, 1, (64, 20, 2)).astype(np.float32))
    w = w - w[:, 7:8]  # relative to the last observed point, as in training
    nb = torch.from_numpy(rng.normal(0, 1, (64, 3, 4)).astype(np.float32))
    cfg = {"rotate": False, "mirror": False, "speed_scale": None, "obs_noise_m": 0.1}
    w2, nb2 = augment(w, nb, cfg, np.random.default_rng(1), obs=8)
    shift = w[:, 8:9] - w2[:, 8:9]  # the whole future moves by the jitter of the last observed point
    np.testing.assert_allclose(w2[:, 7].numpy(), 0.0, atol=1e-6)  # re-centred on it
    np.testing.assert_allclose((w[:, 8:] - w2[:, 8:]).numpy(), shift.expand(-1, 12, -1).numpy(), atol=1e-5)
    np.testing.assert_allclose((nb[..., :2] - nb2[..., :2]).numpy(), shift.expand(-1, 3, -1).numpy(), atol=1e-5)
    np.testing.assert_allclose(nb2[..., 2:].numpy(), nb[..., 2:].numpy())  # velocities are not jittered
    jitter = (w2[:, :7] - w[:, :7]) + shift  # each observed step's own noise
    assert 0.08 < float(jitter.std()) < 0.12
    with pytest.raises(SafelandError, match="obs_noise_m"):
        augment(w, None, {**cfg, "obs_noise_m": -0.1}, rng)


def test_shipped_model_is_social_and_its_neighbours_help_on_real_data(shared_data, one_thread):
    """The shipped ensemble reads neighbours (FORECAST_MODEL_CARD.md); on real ETH/UCY validation windows it is
    better with them than without (measured 0.372 vs 0.398 m ADE on these 2,800 windows)."""
    from safeland.dynamic.forecast import load_predictor
    from safeland.dynamic.forecast.data import load_windows
    from safeland.dynamic.forecast.evaluate import evaluate_windows

    p = load_predictor()
    assert p.neighbours == 8
    d = load_windows("eth_ucy", shared_data / "trajectories" / "eth_ucy", 8, 12, scene="univ", split="val",
                     neighbours=p.neighbours)
    with_nb = evaluate_windows(p, d["windows"], 8, d["m_per_unit"], d["neighbours"])
    alone = evaluate_windows(p, d["windows"], 8, d["m_per_unit"])
    assert with_nb["n"] == 2800
    assert with_nb["ade"] < 0.97 * alone["ade"] and with_nb["fde"] < 0.97 * alone["fde"]
