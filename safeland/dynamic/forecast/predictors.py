"""The forecaster interface (`Forecaster`), the constant-velocity baseline, history padding and ADE/FDE.

A forecaster maps observed positions `obs` float (N, T_obs, 2) to a `Forecast` of the next T_pred positions
in the same units, with a per-step isotropic uncertainty `sigma`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from safeland.errors import SafelandError


@dataclass
class Forecast:
    """Predicted future positions.

    Attributes:
        mean: float64 (N, T_pred, 2) predicted positions, same units as the observations.
        sigma: float64 (T_pred,) or (N, T_pred) per-step standard deviation of the error along each axis
            (isotropic Gaussian model), same units; None when the predictor was never calibrated.
    """

    mean: np.ndarray
    sigma: np.ndarray | None = None


class Forecaster(Protocol):
    """Anything with `predict(obs (N, T_obs, 2)) -> Forecast` and a horizon `pred_len`: `ConstantVelocity`,
    `seq2seq.Seq2SeqPredictor`. (Not `safeland.static.predictor.Predictor`, which turns an image into a safety map.)"""

    pred_len: int

    def predict(self, obs: np.ndarray) -> Forecast: ...


def check_obs(obs: np.ndarray, min_len: int = 2) -> np.ndarray:
    """Validate observations: float64 (N, T_obs, 2), finite, T_obs >= min_len."""
    a = np.asarray(obs, dtype=np.float64)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[2] != 2:
        raise SafelandError(f"observed tracks must have shape (N, T_obs, 2), got {a.shape}")
    if a.shape[1] < min_len:
        raise SafelandError(f"observed tracks need at least {min_len} points, got {a.shape[1]}")
    if not np.isfinite(a).all():
        raise SafelandError("observed tracks contain NaN or infinite values; pad short histories with "
                            "extrapolate_history first")
    return a


def extrapolate_history(points: np.ndarray, obs_len: int) -> np.ndarray:
    """Pad a short history to `obs_len` points by extrapolating backwards at its average velocity.

    The thesis' rule for agents that just entered the view: the missing past points continue the track's
    mean velocity (first to last observed point) backwards in time. A single point gives a standing agent.

    Args:
        points: float (T, 2) observed positions, oldest first, 1 <= T; T >= obs_len keeps the last obs_len.
        obs_len: number of points wanted.

    Returns:
        float64 (obs_len, 2).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 1:
        raise SafelandError(f"a track history must have shape (T >= 1, 2), got {p.shape}")
    if not np.isfinite(p).all():
        raise SafelandError("a track history contains NaN or infinite values")
    t = p.shape[0]
    if t >= obs_len:
        return p[-obs_len:].copy()
    v = (p[-1] - p[0]) / (t - 1) if t > 1 else np.zeros(2)
    k = np.arange(obs_len - t, 0, -1, dtype=np.float64)[:, None]  # steps before the first point
    return np.concatenate([p[0] - k * v, p], axis=0)


class ConstantVelocity:
    """Constant-velocity baseline: repeats the last observed step (displacement per frame).

    Args:
        pred_len: number of future steps.
        sigma: optional float (pred_len,) per-step error std in data units (see `calibrate`).
        sigma_by_speed, speed_edges: optional (bins, pred_len) sigma per bin of the last observed speed and the
            inner bin edges (data units per step), as `calibrate(..., speed_edges=...)` sets them; then
            `predict` gives each track its bin's row, (N, pred_len).
    """

    name = "cv"

    def __init__(self, pred_len: int = 12, sigma: np.ndarray | None = None,
                 sigma_by_speed: np.ndarray | None = None, speed_edges: np.ndarray | None = None):
        self.pred_len = int(pred_len)
        self.sigma = None if sigma is None else np.asarray(sigma, dtype=np.float64)
        self.sigma_by_speed = None if sigma_by_speed is None else np.asarray(sigma_by_speed, dtype=np.float64)
        self.speed_edges = None if speed_edges is None else np.asarray(speed_edges, dtype=np.float64)
        if (self.sigma_by_speed is None) != (self.speed_edges is None):
            raise SafelandError("sigma_by_speed and speed_edges go together")

    def predict(self, obs: np.ndarray) -> Forecast:
        obs = check_obs(obs)
        v = obs[:, -1] - obs[:, -2]
        steps = np.arange(1, self.pred_len + 1, dtype=np.float64)[None, :, None]
        sigma = self.sigma if self.sigma_by_speed is None else self.sigma_by_speed[speed_bins(obs, self.speed_edges)]
        return Forecast(mean=obs[:, -1:, :] + steps * v[:, None, :], sigma=sigma)

    def calibrate(self, obs: np.ndarray, future: np.ndarray, speed_edges: np.ndarray | None = None) -> np.ndarray:
        """Set and return `sigma` from residuals on held-out windows (see `residual_sigma`); with `speed_edges`
        (inner bin edges of the last observed speed, data units per step) also `sigma_by_speed`, which
        `predict` then uses, and return that table."""
        pred = self.predict(obs).mean
        self.sigma = residual_sigma(pred, future)
        self.sigma_by_speed = self.speed_edges = None
        if speed_edges is None:
            return self.sigma
        self.speed_edges = np.asarray(speed_edges, dtype=np.float64)
        self.sigma_by_speed = residual_sigma_by_speed(pred, future, obs, self.speed_edges)
        return self.sigma_by_speed


def residual_sigma(pred: np.ndarray, future: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Per-step isotropic error std: sqrt(mean over windows of |error|^2 / 2), float64 (T_pred,).

    `weights` (N,) makes it a weighted mean (e.g. each data section weighing the same).
    """
    err2 = ((np.asarray(pred) - np.asarray(future)) ** 2).sum(-1)
    w = np.ones(len(err2)) if weights is None else np.asarray(weights, dtype=np.float64)
    return np.sqrt((err2 * w[:, None]).sum(0) / w.sum() / 2.0)


# Speed bins of the speed-conditioned sigma, by the last observed speed (m/s): standing or slow, walking
# slowly, walking, fast (runners, bikes). Errors grow with speed: one sigma for all would be too wide for a
# standing person and too narrow for a cyclist.
SIGMA_SPEED_EDGES_M_S = (0.3, 1.0, 1.6)


def speed_bins(obs: np.ndarray, edges_per_step: np.ndarray) -> np.ndarray:
    """Bin index (N,) of each track's last observed displacement (obs (N, T, 2)) against `edges_per_step`
    (the inner bin edges in the same units per step)."""
    speed = np.linalg.norm(np.asarray(obs)[:, -1] - np.asarray(obs)[:, -2], axis=-1)
    return np.searchsorted(np.asarray(edges_per_step, dtype=np.float64), speed, side="right")


def residual_sigma_by_speed(pred: np.ndarray, future: np.ndarray, obs: np.ndarray, edges_per_step: np.ndarray,
                            weights: np.ndarray | None = None, min_windows: int = 30) -> np.ndarray:
    """`residual_sigma` per speed bin (see `speed_bins`): float64 (len(edges) + 1, T_pred).

    A bin with fewer than `min_windows` windows gets the sigma of all windows (too few to estimate it).
    """
    b = speed_bins(obs, edges_per_step)
    w = np.ones(len(b)) if weights is None else np.asarray(weights, dtype=np.float64)
    overall = residual_sigma(pred, future, w)
    rows = []
    for i in range(len(edges_per_step) + 1):
        m = b == i
        rows.append(residual_sigma(pred[m], future[m], w[m]) if m.sum() >= min_windows else overall)
    return np.stack(rows)


def ade_fde(pred: np.ndarray, future: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-window average and final displacement errors.

    Args:
        pred, future: (N, T_pred, 2) in the same units.

    Returns:
        (ade (N,), fde (N,)) Euclidean errors in those units.
    """
    d = np.linalg.norm(np.asarray(pred, dtype=np.float64) - np.asarray(future, dtype=np.float64), axis=-1)
    return d.mean(1), d[:, -1]
