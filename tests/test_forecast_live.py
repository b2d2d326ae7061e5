"""LiveForecaster: frame-by-frame forecasts from tracker output, the same as replaying the recording."""

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.dynamic.forecast.data import TrackSet, neighbour_states, window_rows
from safeland.dynamic.forecast.live import LiveForecaster
from safeland.dynamic.forecast.memory import SceneMemory, replay
from safeland.dynamic.forecast.predictors import ConstantVelocity

OBS, PRED, STEP = 8, 12, 10


def _recording(seed: int = 0) -> TrackSet:
    """Agents walking through a 20 m square, each for 20-40 samples, some at the same time."""
    rng = np.random.default_rng(seed)
    rows = []
    for agent in range(14):
        start, n = int(rng.integers(0, 40)), int(rng.integers(20, 40))
        p, v = rng.uniform(0, 20, 2), rng.normal(0, 0.5, 2)
        for k in range(n):
            v = v + rng.normal(0, 0.05, 2) + np.array([0.0, 0.02])  # everyone drifts the same way (scene flow)
            p = p + v
            rows.append(((start + k) * STEP, agent, *p))
    a = np.array(rows)
    return TrackSet(frame=a[:, 0].astype(np.int64), track=a[:, 1].astype(np.int64), xy=a[:, 2:4],
                    frame_step=STEP, unit="m", m_per_unit=1.0, source="synthetic")


def _run_live(live: LiveForecaster, ts: TrackSet) -> dict:
    out = {}
    for f in np.unique(ts.frame):
        m = ts.frame == f
        fc = live.update(int(f), ts.track[m], ts.xy[m])
        sigma = np.broadcast_to(fc.sigma, fc.mean.shape[:2]) if fc.sigma is not None else [None] * len(fc.mean)
        for t, mean, sig in zip(ts.track[m], fc.mean, sigma):
            out[int(f), int(t)] = (mean, sig)
    return out


def test_live_forecasts_equal_the_replay_of_the_recording():
    from safeland.dynamic.forecast import load_predictor

    ts = _recording()
    p = load_predictor()
    rows = window_rows(ts, OBS, PRED)
    last = rows[:, OBS - 1]
    w = ts.xy[rows]
    nb = neighbour_states(ts, ts.frame[last], ts.track[last], p.neighbours)
    raw = p.predict(w[:, :OBS], neighbours=nb).mean
    want = replay(w, raw, ts.frame[last], STEP, SceneMemory())
    live = LiveForecaster(p, frame_step=STEP)
    got = _run_live(live, ts)
    assert len(rows) > 50 and len(live.memory) > 0
    for i, (f, t) in enumerate(zip(ts.frame[last], ts.track[last])):
        np.testing.assert_allclose(got[int(f), int(t)][0], want[i], atol=1e-5)
    # the memory also re-calibrates sigma, the same live as in the replay
    prior = p.predict(w[:, :OBS], neighbours=nb).sigma
    _, want_sigma = replay(w, raw, ts.frame[last], STEP, SceneMemory(), sigma=prior)
    for i, (f, t) in enumerate(zip(ts.frame[last], ts.track[last])):
        np.testing.assert_allclose(got[int(f), int(t)][1], want_sigma[i], atol=1e-5)
    assert not np.allclose(want_sigma, prior)
    assert not np.allclose(want, raw)  # the memory did correct them
    plain = _run_live(LiveForecaster(p, memory=None, frame_step=STEP), ts)
    for i, (f, t) in enumerate(zip(ts.frame[last], ts.track[last])):
        np.testing.assert_allclose(plain[int(f), int(t)][0], raw[i], atol=1e-5)
        np.testing.assert_allclose(plain[int(f), int(t)][1], prior[i], atol=1e-6)


def test_live_forecaster_short_tracks_units_and_errors():
    live = LiveForecaster(ConstantVelocity(PRED), gsd_m=0.05, frame_step=1)
    assert live.update(0, [], np.zeros((0, 2))).mean.shape == (0, PRED, 2)
    fc = live.update(1, [7], [[100.0, 100.0]])  # one point: a standing agent
    np.testing.assert_allclose(fc.mean[0], 100.0)
    fc = live.update(2, [7, 8], [[102.0, 100.0], [0.0, 0.0]])
    np.testing.assert_allclose(fc.mean[0, -1], [102.0 + 2.0 * PRED, 100.0])  # constant velocity, pixels
    with pytest.raises(SafelandError, match="not after"):
        live.update(2, [7], [[0.0, 0.0]])
    with pytest.raises(SafelandError, match="unique ids"):
        live.update(3, [7, 7], [[0.0, 0.0], [1.0, 1.0]])
    with pytest.raises(SafelandError, match="gsd_m must be > 0"):
        LiveForecaster(ConstantVelocity(PRED), gsd_m=0)


def test_live_forecaster_forgets_old_positions():
    live = LiveForecaster(ConstantVelocity(PRED), frame_step=1)
    for f in range(100):
        live.update(f, [f % 3], [[float(f), 0.0]])
    assert max(len(s) for s in live._seen.values()) <= OBS + PRED + 1
    assert all(made > 100 - PRED - 2 for made, *_ in live._pending)


def test_live_forecaster_under_a_moving_camera():
    """Image positions + the camera's ego-motion give the ground-frame forecasts, seen in the current image."""
    from safeland.dynamic.egomotion import map_points, random_homography

    ts = _recording(1)
    ground = LiveForecaster(ConstantVelocity(PRED), frame_step=STEP)
    camera = LiveForecaster(ConstantVelocity(PRED), frame_step=STEP)
    rng = np.random.default_rng(3)
    H = np.eye(3)
    for f in np.unique(ts.frame):
        H = random_homography((100, 100), rng, max_shift_frac=0.02, max_rot_deg=2) @ H  # ground -> this image
        m = ts.frame == f
        want = ground.update(int(f), ts.track[m], ts.xy[m]).mean
        got = camera.update(int(f), ts.track[m], map_points(H, ts.xy[m]), H_ref_to_cur=H).mean
        np.testing.assert_allclose(got, map_points(H, want.reshape(-1, 2)).reshape(want.shape), atol=1e-6)
    assert len(camera.memory) == len(ground.memory) > 0
    # a new reference (the ego-motion lost track): the past can no longer be placed, so it is dropped
    fc = camera.update(int(ts.frame.max()) + STEP, [0], [[5.0, 5.0]], H_ref_to_cur=np.eye(3), reference_index=1)
    np.testing.assert_allclose(fc.mean[0], 5.0)  # one point: a standing agent
    assert len(camera.memory) == 0 and camera.reference_index == 1
    with pytest.raises(SafelandError, match="invertible"):
        camera.update(int(ts.frame.max()) + 2 * STEP, [0], [[5.0, 5.0]], H_ref_to_cur=np.zeros((3, 3)),
                      reference_index=1)
