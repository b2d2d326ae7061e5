"""Scene memory: correct forecasts with the errors made on earlier agents that passed the same way.

A drone that hovers over a scene sees people walk through it for minutes, and where one walker had to bend
around a bench or turn into a doorway, the next one will too, whatever the forecaster learnt elsewhere.
`SceneMemory` keeps, for every forecast whose future has happened, where the agent was, how fast it was
going and the forecast's error (truth - forecast, per step). A new forecast is corrected by the average error
of the remembered agents that were near it and moving alike (Gaussian weights on last position and last
velocity), shrunk towards zero while little is known:

    correction = sum_j w_j * error_j / (sum_j w_j + shrink)

Everything is in metres in one ground-fixed frame (under a moving camera: map tracks through the ego-motion
homography first). Strictly causal in use: call `update` only with futures that have happened.
`replay` runs a whole recording in time order for evaluation. Measured in docs/forecast.md ("Scene memory").
"""

from __future__ import annotations

import numpy as np

from safeland.errors import SafelandError

# Chosen on the ETH/UCY leave-one-out validation files (benchmarks/scene_memory_forecast.py)
DEFAULT_RADIUS_M = 2.0
DEFAULT_VELOCITY_M_S = 0.3
DEFAULT_SHRINK = 32.0
DEFAULT_MAX_ITEMS = 50_000




class SceneMemory:
    """Online, causal correction of forecasts from the scene's own past traffic.

    Args:
        radius_m: Gaussian width on the last observed position (metres).
        velocity_m_s: Gaussian width on the last observed velocity (m/s).
        shrink: pseudo-count that pulls the correction to zero where few similar agents were seen.
        max_items: how many remembered forecasts to keep (the oldest are dropped first).
        dt_s: time between track samples (0.4 s at the 2.5 fps protocol).
    """

    def __init__(self, radius_m: float = DEFAULT_RADIUS_M, velocity_m_s: float = DEFAULT_VELOCITY_M_S,
                 shrink: float = DEFAULT_SHRINK, max_items: int = DEFAULT_MAX_ITEMS, dt_s: float = 0.4):
        for name, v in (("radius_m", radius_m), ("velocity_m_s", velocity_m_s), ("dt_s", dt_s)):
            if not float(v) > 0:
                raise SafelandError(f"scene memory: {name} must be > 0, got {v}")
        if not float(shrink) >= 0 or int(max_items) < 1:
            raise SafelandError(f"scene memory: shrink must be >= 0 and max_items >= 1, got {shrink}, {max_items}")
        self.radius_m, self.velocity_m_s, self.shrink = float(radius_m), float(velocity_m_s), float(shrink)
        self.max_items, self.dt_s = int(max_items), float(dt_s)
        self._state = self._err = None  # (M, 4) scaled last states (`_scaled_state`), (M, P, 2) errors

    def __len__(self) -> int:
        return 0 if self._state is None else len(self._state)

    def _scaled_state(self, obs: np.ndarray) -> np.ndarray:
        """Last position / radius_m and last velocity / velocity_m_s of tracks (N, T, 2): (N, 4), so that both
        Gaussian weights are one squared distance."""
        vel = (obs[:, -1] - obs[:, -2]) / self.dt_s
        return np.concatenate([obs[:, -1] / self.radius_m, vel / self.velocity_m_s], axis=1)

    def settings(self) -> dict:
        return {"radius_m": self.radius_m, "velocity_m_s": self.velocity_m_s, "shrink": self.shrink,
                "max_items": self.max_items, "dt_s": self.dt_s}

    def update(self, obs: np.ndarray, pred: np.ndarray, future: np.ndarray) -> None:
        """Remember forecasts whose future has happened: observed tracks (N, T, 2), the forecasts made from
        them (N, P, 2) and what the agents then did (N, P, 2), metres."""
        obs, pred, future = (np.asarray(a, np.float64) for a in (obs, pred, future))
        if obs.ndim != 3 or obs.shape[1] < 2 or pred.shape != future.shape or len(pred) != len(obs):
            raise SafelandError(f"scene memory: update needs obs (N, T>=2, 2) and pred, future (N, P, 2) alike, "
                                f"got {obs.shape}, {pred.shape}, {future.shape}")
        if self._err is not None and pred.shape[1:] != self._err.shape[1:]:
            raise SafelandError(f"scene memory: forecasts of {pred.shape[1]} steps, but it holds "
                                f"{self._err.shape[1]}-step ones")
        ok = np.isfinite(obs[:, -2:]).all(axis=(1, 2)) & np.isfinite(pred - future).all(axis=(1, 2))
        state, err = self._scaled_state(obs[ok]), (future - pred)[ok]
        if self._state is not None:
            state, err = np.concatenate([self._state, state]), np.concatenate([self._err, err])
        keep = slice(max(0, len(state) - self.max_items), None)
        self._state, self._err = state[keep], err[keep]

    def correct(self, obs: np.ndarray, pred: np.ndarray) -> np.ndarray:
        """Forecasts (N, P, 2) made from observed tracks (N, T, 2), plus the remembered errors of agents that
        were near and moving alike (unchanged while the memory is empty)."""
        obs, pred = np.asarray(obs, np.float64), np.asarray(pred, np.float64)
        if obs.ndim != 3 or obs.shape[1] < 2 or pred.ndim != 3 or len(pred) != len(obs):
            raise SafelandError(f"scene memory: correct needs obs (N, T>=2, 2) and pred (N, P, 2), "
                                f"got {obs.shape}, {pred.shape}")
        if not len(self) or not len(pred):
            return pred.copy()
        if pred.shape[1:] != self._err.shape[1:]:
            raise SafelandError(f"scene memory: forecasts of {pred.shape[1]} steps, but it holds "
                                f"{self._err.shape[1]}-step ones")
        q, m = self._scaled_state(obs), self._state
        d2 = (q * q).sum(1)[:, None] + (m * m).sum(1)[None] - 2.0 * q @ m.T  # matrix products
        w = np.nan_to_num(np.exp(-0.5 * np.maximum(d2, 0.0)))  # tracks with unknown last states: no correction
        corr = (w @ self._err.reshape(len(m), -1)) / (w.sum(1)[:, None] + self.shrink + 1e-12)
        return pred + corr.reshape(pred.shape)


def replay(windows: np.ndarray, pred: np.ndarray, last_frame: np.ndarray, frame_step: int,
           memory: SceneMemory | None = None, obs: int = 8) -> np.ndarray:
    """Scene-memory forecasts for one recording, as a live system would have made them.

    Windows are visited in the order of their last observed frame t; before the forecasts at t are corrected,
    every window whose whole future had happened by t (last future frame <= t) is remembered.

    Args:
        windows: (N, obs + P, 2) observed + true future positions, metres.
        pred: (N, P, 2) the forecaster's predictions from the observed part, metres.
        last_frame: (N,) frame id of each window's last observed sample.
        frame_step: frame-id difference between samples.
        memory: the memory to use (default settings if None); it is filled as the replay goes.

    Returns:
        (N, P, 2) corrected forecasts, in the input order.
    """
    windows, pred = np.asarray(windows, np.float64), np.asarray(pred, np.float64)
    last_frame = np.asarray(last_frame, np.int64)
    if windows.ndim != 3 or pred.shape != (len(windows), windows.shape[1] - obs, 2) or len(last_frame) != len(pred):
        raise SafelandError(f"scene memory replay: windows (N, obs + P, 2), pred (N, P, 2) and last_frame (N,) "
                            f"must agree, got {windows.shape}, {pred.shape}, {last_frame.shape}")
    memory = SceneMemory() if memory is None else memory  # (an empty memory is falsy: len 0)
    out = pred.copy()
    ended = last_frame + pred.shape[1] * int(frame_step)
    by_end = np.argsort(ended, kind="stable")
    by_frame = np.argsort(last_frame, kind="stable")
    frames, starts = np.unique(last_frame[by_frame], return_index=True)
    done = 0
    for t, q in zip(frames, np.split(by_frame, starts[1:])):
        stop = int(np.searchsorted(ended[by_end], t, side="right"))
        if stop > done:
            j = by_end[done:stop]
            memory.update(windows[j, :obs], pred[j], windows[j, obs:])
            done = stop
        out[q] = memory.correct(windows[q, :obs], pred[q])
    return out
