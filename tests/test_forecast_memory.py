"""Scene memory (safeland.dynamic.forecast.memory): causal replay, the online object, evaluation and the CLI."""

import json

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.dynamic.forecast.memory import SceneMemory, replay

OBS, PRED = 8, 12


def _walks(n: int, y0: float = 0.0) -> np.ndarray:
    """n identical straight walks at 1 m/s along x (2.5 fps), obs + pred steps."""
    t = np.arange(OBS + PRED, dtype=float)
    return np.stack([np.stack([t * 0.4, np.full_like(t, y0)], -1)] * n)


def test_replay_is_causal_and_learns_a_shared_error():
    windows = _walks(6)
    pred = windows[:, OBS:] - np.array([0.0, 1.0])  # every forecast is 1 m off to the right
    last_frame = np.arange(6) * 100  # window i's future ends at 100 i + 120 (12 steps of 10 frames)
    out = replay(windows, pred, last_frame, 10, SceneMemory(shrink=0.01))
    err = np.abs(out - windows[:, OBS:]).max(axis=(1, 2))
    np.testing.assert_allclose(err[:2], 1.0)  # nothing had happened yet when they were made: unchanged
    assert (err[2:] < 0.01).all()  # windows 0 .. i-2 had finished: their error is learnt


def test_replay_equals_the_online_object_used_frame_by_frame():
    rng = np.random.default_rng(0)
    windows = np.cumsum(rng.normal(0, 0.3, (40, OBS + PRED, 2)), axis=1)
    pred = windows[:, OBS - 1:OBS] + rng.normal(0, 0.5, (40, PRED, 2))
    last_frame = rng.integers(0, 30, 40) * 10
    want = replay(windows, pred, last_frame, 10)
    live, got, seen = SceneMemory(), np.empty_like(pred), np.zeros(40, bool)
    every = np.empty((len(live.candidates),) + pred.shape)  # each candidate setting's forecasts, to score them
    for t in range(0, 300, 10):  # a live system: at each frame, learn what has happened, then forecast
        done = ~seen & (last_frame + PRED * 10 <= t)
        live.update(windows[done, :OBS], pred[done], windows[done, OBS:], candidates=every[:, done])
        seen |= done
        now = last_frame == t
        got[now], every[:, now] = live.correct(windows[now, :OBS], pred[now], candidates=True)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert not np.allclose(want, pred)
    assert live.scored == 40 - (last_frame + PRED * 10 > 290).sum()


def test_memory_follows_the_setting_that_has_erred_least():
    """A shared bias (everyone's forecast 1 m off) wants the weakest shrink; errors that are noise, none."""
    rng = np.random.default_rng(1)
    n = 60
    windows = _walks(n) + rng.normal(0, 0.02, (n, OBS + PRED, 2))
    last_frame = np.arange(n) * 40  # one agent every 1.6 s: many forecasts are scored before the last ones
    biased = windows[:, OBS:] - np.array([0.0, 1.0])
    mem = SceneMemory()
    assert mem.leader(speed_m_s=1.0) == {"radius_m": 2.0, "velocity_m_s": 0.3, "shrink": 32.0}  # before any score
    out = replay(windows, biased, last_frame, 10, mem)
    assert mem.leader(speed_m_s=1.0)["shrink"] == 1.0
    assert np.abs(out - windows[:, OBS:])[-10:].max() < 0.15  # the late agents' forecasts are nearly right
    noisy = windows[:, OBS:] + rng.normal(0, 0.5, (n, PRED, 2))  # errors that carry nothing from agent to agent
    mem = SceneMemory()
    out = replay(windows, noisy, last_frame, 10, mem)
    assert mem.leader(speed_m_s=1.0) is None  # no correction scored best
    np.testing.assert_array_equal(out[-10:], noisy[-10:])
    again = SceneMemory(**mem.settings())  # settings() rebuilds an empty memory with the same candidates
    assert again.candidates == mem.candidates and len(again) == 0 and again.scored == 0
    forget = SceneMemory(half_life=10)  # scores: summed ADE, halved by every 10 newly scored forecasts
    w = _walks(10)
    off = np.arange(len(forget.candidates))[:, None, None, None] * np.array([0.1, 0.0])  # candidate i: 0.1 i m
    forget.update(w[:, :OBS], w[:, OBS:], w[:, OBS:], candidates=w[None, :, OBS:] + off)
    walking = 2  # 1 m/s is in the third speed group (0.6-1.2 m/s); the other groups have scored nothing
    np.testing.assert_allclose(forget.score[walking], 10 * 0.1 * np.arange(len(forget.candidates)))
    assert forget.scored == 10 and not np.delete(forget.score, walking, axis=0).any()
    forget.update(w[:, :OBS], w[:, OBS:], w[:, OBS:], candidates=np.broadcast_to(w[None, :, OBS:], off.shape[:1] +
                                                                                 w[:, OBS:].shape))
    np.testing.assert_allclose(forget.score[walking], 0.5 * np.arange(len(forget.candidates)))
    with pytest.raises(SafelandError, match="half_life"):
        SceneMemory(half_life=0)
    with pytest.raises(SafelandError, match="not one of the candidate"):
        SceneMemory(start=(2.0, 0.3, 5.0))
    with pytest.raises(SafelandError, match="speed_groups_m_s"):
        SceneMemory(speed_groups_m_s=(1.0, 0.5))
    with pytest.raises(SafelandError, match="per speed group"):
        SceneMemory().leader()
    one = SceneMemory(radius_m=1.0, velocity_m_s=0.3, shrink=8.0)  # single values: one fixed setting
    assert one.candidates == [(1.0, 0.3, 8.0)] and one.leader() == {"radius_m": 1.0, "velocity_m_s": 0.3,
                                                                    "shrink": 8.0}


def test_memory_chooses_per_speed_group():
    """Walkers share a bias the memory should follow; standing agents' errors are noise it should leave alone."""
    rng = np.random.default_rng(2)
    n = 80
    walk = _walks(n) + rng.normal(0, 0.02, (n, OBS + PRED, 2))
    stand = np.broadcast_to(np.array([0.0, 5.0]), walk.shape) + rng.normal(0, 0.01, walk.shape)
    windows = np.concatenate([walk, stand])
    pred = np.concatenate([walk[:, OBS:] - np.array([0.0, 1.0]),  # walkers: 1 m off, all the same way
                           stand[:, OBS:] + rng.normal(0, 0.5, (n, PRED, 2))])  # standing: noise
    last_frame = np.tile(np.arange(n) * 40, 2)
    mem = SceneMemory()
    out = replay(windows, pred, last_frame, 10, mem)
    groups = mem.leaders()
    assert [g["speed_m_s"] for g in groups] == [[0.0, 0.2], [0.2, 0.6], [0.6, 1.2], [1.2, None]]
    assert groups[0]["setting"] is None and groups[0]["scored"] > 50  # standing: no correction
    assert groups[2]["setting"]["shrink"] == 1.0 and groups[2]["scored"] > 50  # walking: follow the bias
    assert groups[1]["scored"] == groups[3]["scored"] == 0
    assert mem.leader(speed_m_s=0.0) is None and mem.leader(speed_m_s=1.0) == groups[2]["setting"]
    np.testing.assert_array_equal(out[n:][-10:], pred[n:][-10:])  # the late standing agents: left alone
    one = SceneMemory(speed_groups_m_s=())  # one choice for all: the walkers' setting also moves standing agents
    single = replay(windows, pred, last_frame, 10, one)
    assert len(one.leaders()) == 1 and one.leader() == groups[2]["setting"]
    assert not np.allclose(single[n:][-10:], pred[n:][-10:])


def test_memory_sigma_blends_the_forecasters_spread_with_the_scenes_errors():
    """sigma^2 = (k prior^2 + sum |error|^2 / 2) / (k + n) in the track's speed group, for the setting in use."""
    walk = _walks(10)  # 1 m/s: the walking group (0.6-1.2 m/s)
    off = np.zeros((10, PRED, 2))
    off[:, :, 0] = 0.3 * np.arange(1, PRED + 1)  # every forecast falls behind by 0.3 m per step
    mem = SceneMemory(radius_m=1.0, velocity_m_s=0.3, shrink=8.0, half_life=None, sigma_prior_count=5.0)
    prior = np.full(PRED, 0.2)
    np.testing.assert_array_equal(mem.sigma(walk[:2, :OBS], prior), np.full((2, PRED), 0.2))  # nothing scored yet
    forecast = walk[:, OBS:] - off
    mem.update(walk[:, :OBS], forecast, walk[:, OBS:], candidates=forecast[None])
    want = np.sqrt((5.0 * 0.2 ** 2 + 10 * off[0, :, 0] ** 2 / 2.0) / (5.0 + 10))
    np.testing.assert_allclose(mem.sigma(walk[:3, :OBS], prior), np.tile(want, (3, 1)))
    standing = np.zeros((1, OBS, 2))  # another speed group: nothing scored there, the forecaster's sigma stays
    np.testing.assert_allclose(mem.sigma(standing, np.full((1, PRED), 0.4)), 0.4)
    assert mem.sigma(standing, None) is None
    fixed = SceneMemory(sigma_prior_count=None)
    fixed.update(walk[:, :OBS], forecast, walk[:, OBS:], candidates=np.repeat(forecast[None], 19, 0))
    np.testing.assert_array_equal(fixed.sigma(walk[:1, :OBS], prior), prior[None])
    with pytest.raises(SafelandError, match="sigma_prior_count"):
        SceneMemory(sigma_prior_count=0)
    with pytest.raises(SafelandError, match="prior of shape"):
        mem.sigma(walk[:3, :OBS], np.ones((2, PRED)))
    with pytest.raises(SafelandError, match="sigma of 6 steps"):
        mem.sigma(walk[:3, :OBS], np.ones(6))


def test_memory_only_uses_agents_near_and_moving_alike():
    mem = SceneMemory(radius_m=1.0, velocity_m_s=0.3, shrink=1e-3)
    past = _walks(1)
    mem.update(past[:, :OBS], past[:, OBS:] + 1.0, past[:, OBS:])  # its forecast was 1 m too far (x and y)
    here = past[:, :OBS]
    far = _walks(1, y0=10.0)[:, :OBS]
    back = here[:, ::-1] + (here[:, -1:] - here[:, :1])  # same last place, walking the other way
    base = np.zeros((1, PRED, 2))
    np.testing.assert_allclose(mem.correct(here, base), -1.0, rtol=1e-2)
    np.testing.assert_allclose(mem.correct(far, base), 0.0, atol=1e-6)
    np.testing.assert_allclose(mem.correct(back, base), 0.0, atol=1e-6)


def test_memory_capacity_empty_state_and_errors():
    mem = SceneMemory(max_items=3)
    w = _walks(5)
    np.testing.assert_array_equal(mem.correct(w[:, :OBS], w[:, OBS:]), w[:, OBS:])  # empty: unchanged
    mem.update(w[:, :OBS], w[:, OBS:], w[:, OBS:])
    assert len(mem) == 3  # the oldest two were dropped
    nan = w.copy()
    nan[0, OBS - 1] = np.nan
    mem.update(nan[:1, :OBS], w[:1, OBS:], w[:1, OBS:])
    assert len(mem) == 3  # a track with an unknown last position teaches nothing
    with pytest.raises(SafelandError, match="radius_m"):
        SceneMemory(radius_m=0)
    with pytest.raises(SafelandError, match="shrink"):
        SceneMemory(shrink=-1)
    with pytest.raises(SafelandError, match="holds 12-step"):
        mem.correct(w[:, :OBS], w[:, OBS:OBS + 6])
    with pytest.raises(SafelandError, match="update needs"):
        mem.update(w[:, :OBS], w[:, OBS:], w[:2, OBS:])
    with pytest.raises(SafelandError, match="candidates must be"):
        mem.update(w[:, :OBS], w[:, OBS:], w[:, OBS:], candidates=np.zeros((2, 5, PRED, 2)))
    with pytest.raises(SafelandError, match="at least one value"):
        SceneMemory(shrink=())
    with pytest.raises(SafelandError, match="must agree"):
        replay(w, w[:, OBS:], np.zeros(4), 10)


def test_forecast_eval_scene_memory_cli(tmp_path, capsys):
    """On a recording where everyone swerves the same way at the same place, the memory learns the swerve."""
    from safeland.cli import main

    rows = []
    for agent in range(30):  # one agent every 4 s, each walking 20 steps along x, then swerving in y
        for k in range(20):
            frame = (agent * 10 + k) * 10
            rows.append((frame, agent, k * 0.4, 0.0 if k < 8 else 0.05 * (k - 7) ** 2))
    root = tmp_path / "eth_ucy"
    (root / "hotel" / "test").mkdir(parents=True)
    (root / "hotel" / "test" / "walk.txt").write_text("".join(f"{f}\t{a}\t{x:.4f}\t{y:.4f}\n" for f, a, x, y in rows))
    args = ["forecast-eval", "--dataset", "eth_ucy", "--root", str(root), "--scene", "hotel", "--model", "cv"]
    assert main(args + ["--json", str(tmp_path / "cv.json")]) == 0
    assert main(args + ["--scene-memory", "--json", str(tmp_path / "mem.json")]) == 0
    cv, mem = (json.loads((tmp_path / f).read_text()) for f in ("cv.json", "mem.json"))
    assert cv["scene_memory"] is None and mem["scene_memory"]["radius_m"] == [2.0]
    assert cv["n"] == mem["n"] == 30
    assert mem["ade"] < 0.5 * cv["ade"]  # the later agents' swerve is foreseen
    (choice,) = mem["scene_memory_choice"]  # one recording: the memory ended up correcting, trusting it closely
    walking = choice["leaders"][2]  # they walk at 1 m/s
    assert walking["speed_m_s"] == [0.6, 1.2] and walking["scored"] == choice["scored"] > 20
    assert choice["recording"].endswith("walk.txt") and walking["setting"]["shrink"] <= 4
    capsys.readouterr()
    assert main(["forecast-eval", "--dataset", "mot", "--root", str(_mot(tmp_path)), "--model", "cv",
                 "--obs", "4", "--pred", "4", "--scene-memory"]) == 2
    assert "--gsd-m" in capsys.readouterr().err


def _mot(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("".join(f"{f},1,{10 * f},10,5,5,1,1,1\n" for f in range(1, 12)))
    return p


def test_scene_memory_improves_the_shipped_model_on_a_real_recording(shared_data, one_thread):
    """hotel test recording (the shipped model saw its train part, so only the relative gain is checked)."""
    from safeland.dynamic.forecast import load_predictor
    from safeland.dynamic.forecast.evaluate import evaluate_predictor

    p = load_predictor()
    root = shared_data / "trajectories" / "eth_ucy"
    plain, _ = evaluate_predictor(p, "eth_ucy", root, scene="hotel")
    mem, _ = evaluate_predictor(p, "eth_ucy", root, scene="hotel", scene_memory={})
    assert plain["n"] == mem["n"] == 1197
    assert mem["ade"] < 0.98 * plain["ade"] and mem["fde"] < 0.98 * plain["fde"]
    # the calibration of sigma is reported; the memory's sigma fits this recording's errors better
    assert 0 < plain["within_2sigma"] < 1 and plain["nll_m"] == pytest.approx(plain["nll"])  # metres already
    assert mem["nll"] < plain["nll"]
    fixed, _ = evaluate_predictor(p, "eth_ucy", root, scene="hotel", scene_memory={"sigma_prior_count": None})
    assert fixed["ade"] == pytest.approx(mem["ade"]) and fixed["nll"] > mem["nll"]


def test_gaussian_nll_and_calibration_keys():
    from safeland.dynamic.forecast.evaluate import evaluate_windows, gaussian_nll
    from safeland.dynamic.forecast.predictors import ConstantVelocity

    np.testing.assert_allclose(gaussian_nll(np.array([[2.0]]), np.array([[1.0]])), np.log(2 * np.pi) + 1.0)
    w = _walks(4)
    w[:, OBS:, 1] += 0.5  # everyone drifts 0.5 m sideways after the last observation
    cv = ConstantVelocity(PRED, sigma=np.full(PRED, 0.3))
    res = evaluate_windows(cv, w, OBS, np.full(4, 2.0))  # 2 m per unit
    assert res["within_2sigma"] == 1.0  # 0.5 < 2 * 0.3 at every step
    assert res["nll"] == pytest.approx(np.log(2 * np.pi * 0.09) + 0.25 / 0.18)
    assert res["nll_m"] == pytest.approx(np.log(2 * np.pi * 0.36) + 1.0 / 0.72)
    assert "nll" not in evaluate_windows(ConstantVelocity(PRED), w, OBS)
