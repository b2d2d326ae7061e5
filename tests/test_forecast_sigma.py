"""Speed-conditioned forecast uncertainty: per-bin residual sigma, its use in `predict`, section weighting."""

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.dynamic.forecast.predictors import residual_sigma, residual_sigma_by_speed, speed_bins
from safeland.models.seq2seq import Seq2SeqAttention
from safeland.dynamic.forecast.seq2seq import Seq2SeqPredictor, load_predictor
from safeland.training.forecast import calibration


def _tracks(speeds, obs=8, pred=12):
    """Straight tracks along +x at the given speeds (units per step), (N, obs + pred, 2)."""
    t = np.arange(obs + pred, dtype=np.float64)
    return np.stack([np.stack([v * t, np.zeros_like(t)], -1) for v in speeds])


def test_weighted_residual_sigma_by_hand():
    pred = np.zeros((3, 2, 2))
    future = np.zeros((3, 2, 2))
    future[:, :, 0] = np.array([1.0, 2.0, 4.0])[:, None]
    np.testing.assert_allclose(residual_sigma(pred, future), np.sqrt((1 + 4 + 16) / 3 / 2))
    w = np.array([1.0, 1.0, 2.0])
    np.testing.assert_allclose(residual_sigma(pred, future, w), np.sqrt((1 + 4 + 2 * 16) / 4 / 2))


def test_sigma_by_speed_bins_and_fallback():
    wins = _tracks([0.05] * 40 + [0.8] * 40 + [2.0] * 3)
    obs, future = wins[:, :8], wins[:, 8:]
    pred = future.copy()
    pred[:40, :, 1] += 0.1   # slow tracks: error 0.1
    pred[40:, :, 1] += 1.0   # fast tracks: error 1.0
    edges = np.array([0.1, 1.0])
    np.testing.assert_array_equal(speed_bins(obs, edges), [0] * 40 + [1] * 40 + [2] * 3)
    table = residual_sigma_by_speed(pred, future, obs, edges)
    np.testing.assert_allclose(table[0], 0.1 / np.sqrt(2))
    np.testing.assert_allclose(table[1], 1.0 / np.sqrt(2))
    np.testing.assert_allclose(table[2], residual_sigma(pred, future))  # 3 windows < min_windows: overall


def test_predict_returns_each_tracks_speed_row_in_data_units():
    table = np.array([[0.1] * 12, [0.5] * 12, [2.0] * 12])
    edges_m = np.array([0.12, 0.4])  # metres per step
    p = Seq2SeqPredictor(Seq2SeqAttention(), 8, 12, sigma_m=np.full(12, 0.7), sigma_m_by_speed=table,
                         sigma_speed_edges_m=edges_m)
    obs = _tracks([0.0, 0.2, 1.0])[:, :8]  # metres: bins 0, 1, 2
    np.testing.assert_allclose(p.predict(obs).sigma[:, 0], [0.1, 0.5, 2.0])
    # pixels at 0.05 m/px: speeds 0, 0.2, 1.0 px/step = 0, 0.01, 0.05 m/step -> all bin 0, sigma in pixels
    np.testing.assert_allclose(p.predict(obs, gsd_m=0.05).sigma[:, 3], [0.1 / 0.05] * 3)
    assert p.predict(obs, pred_len=5).sigma.shape == (3, 5)
    old = Seq2SeqPredictor(Seq2SeqAttention(), 8, 12, sigma_m=np.full(12, 0.7))  # checkpoints before the bins
    assert old.predict(obs).sigma.shape == (12,)
    with pytest.raises(SafelandError, match="one row per speed bin"):
        Seq2SeqPredictor(Seq2SeqAttention(), 8, 12, sigma_m_by_speed=table, sigma_speed_edges_m=np.array([0.1]))


def test_calibration_weighs_each_data_section_the_same():
    wins = _tracks([1.0] * 90 + [1.0] * 10)
    rel = wins - wins[:, 7:8]
    p = rel[:, 8:].copy()
    p[:90, :, 1] += 1.0   # 90 windows of section a with error 1
    p[90:, :, 1] += 3.0   # 10 windows of section b with error 3
    source = np.array(["a"] * 90 + ["b"] * 10)
    cal = calibration(p, rel, 8, source)
    np.testing.assert_allclose(cal["sigma_m"], np.sqrt((1 + 9) / 2 / 2))  # not (90 * 1 + 10 * 9) / 100
    assert np.asarray(cal["sigma_m_by_speed"]).shape == (4, 12) and len(cal["sigma_speed_edges_m"]) == 3
    assert "sections weighted equally" in cal["sigma_source"]


def test_shipped_model_sigma_grows_with_speed():
    p = load_predictor()
    table = p.sigma_m_by_speed
    assert table is not None and table.shape == (4, p.pred_len)
    assert table[0, -1] < table[1, -1] and table[0, -1] < table[3, -1]  # standing agents: smallest spread
    assert np.all(np.diff(table, axis=1) > 0)  # and it widens with the horizon in every bin


def test_constant_velocity_speed_calibration():
    from safeland.dynamic.forecast.predictors import ConstantVelocity

    wins = _tracks([0.05] * 40 + [0.8] * 40)
    wins[40:, 8:, 1] += np.arange(1, 13) * 0.1  # the fast tracks drift sideways: CV errs on them only
    cv = ConstantVelocity(12)
    flat = cv.calibrate(wins[:, :8], wins[:, 8:])
    assert flat.shape == (12,) and cv.predict(wins[:, :8]).sigma.shape == (12,)
    table = cv.calibrate(wins[:, :8], wins[:, 8:], speed_edges=[0.1])
    np.testing.assert_allclose(table[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(table[1], np.arange(1, 13) * 0.1 / np.sqrt(2))
    sig = cv.predict(wins[[0, 50], :8]).sigma
    np.testing.assert_allclose(sig, table[[0, 1]])
