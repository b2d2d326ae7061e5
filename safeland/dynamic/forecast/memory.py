"""Scene memory: correct forecasts with the errors made on earlier agents that passed the same way.

A drone that hovers over a scene sees people walk through it for minutes, and where one walker had to bend
around a bench or turn into a doorway, the next one will too, whatever the forecaster learnt elsewhere.
`SceneMemory` keeps, for every forecast whose future has happened, where the agent was, how fast it was
going and the forecast's error (truth - forecast, per step). A new forecast is corrected by the average error
of the remembered agents that were near it and moving alike (Gaussian weights on last position and last
velocity), shrunk towards zero while little is known:

    correction = sum_j w_j * error_j / (sum_j w_j + shrink)

How far to trust the memory depends on the scene: where the forecaster was trained (other hours of the same
place) its errors are mostly noise and a strong shrink is best; in a place it never saw they are a bias that
the memory should follow closely (docs/forecast.md, "Scene memory"). So by default the memory runs several
settings side by side, plus "no correction", and uses the one whose forecasts have erred least so far in this
recording (follow the leader, scored with each setting's own forecasts once their futures have happened).
The choice is made separately for agents at different speeds (standing, slow, walking, fast): the memory
mostly adds noise to a standing agent's forecast while it corrects a walker's bias, and one global choice has
to trade the two.

The memory also re-calibrates the forecaster's uncertainty for the scene: `sigma` blends the forecaster's own
per-step spread (fitted on its validation data) with the errors the leading setting has made here, so buffers
widen where the scene is harder than the validation data and narrow where it is easier.

Everything is in metres in one ground-fixed frame (under a moving camera: map tracks through the ego-motion
homography first). Strictly causal in use: call `update` only with futures that have happened.
`replay` runs a whole recording in time order for evaluation. Measured in docs/forecast.md ("Scene memory").
"""

from __future__ import annotations

import numpy as np

from safeland.errors import SafelandError

# The settings run side by side (every combination, plus no correction). Seen scenes want the strong
# shrink (2 m, 0.3 m/s, 32: best on the leave-one-out validation files), unseen ones a weak one (2 m,
# 0.2 m/s, 1: best over the leave-two-out pseudo-targets); benchmarks/scene_memory_nested.py. The candidate
# grid and the half-life were chosen on both (docs/forecast.md, "Scene memory").
DEFAULT_RADIUS_M = (2.0,)
DEFAULT_VELOCITY_M_S = (0.15, 0.2, 0.3)
DEFAULT_SHRINK = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
DEFAULT_START = (2.0, 0.3, 32.0)  # used until a forecast's future has happened
DEFAULT_HALF_LIFE = 500.0  # scored forecasts: the choice follows what the scene does now, not an hour ago
# Last observed speed (m/s) at which one group's choice hands over to the next: standing / slow / walking / fast.
# Chosen over the pseudo-targets and validation like the grid (docs/forecast.md, "Scene memory").
DEFAULT_SPEED_GROUPS_M_S = (0.2, 0.6, 1.2)
DEFAULT_MAX_ITEMS = 50_000
# How many scored forecasts of a speed group weigh as much as the forecaster's own sigma (docs/forecast.md,
# "Uncertainty with the memory"; chosen over the pseudo-targets and validation).
DEFAULT_SIGMA_PRIOR_COUNT = 100.0


def _values(name: str, v) -> tuple[float, ...]:
    vals = tuple(float(x) for x in (v if isinstance(v, (tuple, list)) else (v,)))
    if not vals:
        raise SafelandError(f"scene memory: {name} needs at least one value")
    return vals


class SceneMemory:
    """Online, causal correction of forecasts from the scene's own past traffic.

    Each of radius_m, velocity_m_s and shrink is one value or several; with several, every combination is a
    candidate setting, "no correction" is one more, and `correct` uses the candidate with the lowest total ADE
    so far (see `update`), older forecasts counting less (`half_life`). The totals are kept, and the choice
    made, separately for each group of agents by last observed speed (`speed_groups_m_s`). One value each
    gives the single fixed setting.

    Args:
        radius_m: Gaussian width on the last observed position (metres).
        velocity_m_s: Gaussian width on the last observed velocity (m/s).
        shrink: pseudo-count that pulls the correction to zero where few similar agents were seen.
        max_items: how many remembered forecasts to keep (the oldest are dropped first).
        dt_s: time between track samples (0.4 s at the 2.5 fps protocol).
        start: the (radius_m, velocity_m_s, shrink) candidate used before any score is known (and among equal
            scores); None = `DEFAULT_START` when it is a candidate, else the strongest shrink of the largest
            widths.
        half_life: how many scored forecasts (of a speed group) halve the weight of its earlier scores (None:
            never forget).
        speed_groups_m_s: increasing speeds (m/s) that split the agents into groups by their last observed
            speed, each with its own choice of setting; () = one choice for all.
        sigma_prior_count: in `sigma`, how many scored forecasts of a group weigh as much as the forecaster's
            own sigma (None: `sigma` returns the forecaster's sigma unchanged).
    """

    def __init__(self, radius_m=DEFAULT_RADIUS_M, velocity_m_s=DEFAULT_VELOCITY_M_S, shrink=DEFAULT_SHRINK,
                 max_items: int = DEFAULT_MAX_ITEMS, dt_s: float = 0.4, start: tuple | None = None,
                 half_life: float | None = DEFAULT_HALF_LIFE, speed_groups_m_s=DEFAULT_SPEED_GROUPS_M_S,
                 sigma_prior_count: float | None = DEFAULT_SIGMA_PRIOR_COUNT):
        radius_m, velocity_m_s, shrink = (_values(n, v) for n, v in
                                          (("radius_m", radius_m), ("velocity_m_s", velocity_m_s), ("shrink", shrink)))
        for name, vals in (("radius_m", radius_m), ("velocity_m_s", velocity_m_s), ("dt_s", (dt_s,))):
            if not all(float(v) > 0 for v in vals):
                raise SafelandError(f"scene memory: {name} must be > 0, got {vals}")
        if not all(k >= 0 for k in shrink) or int(max_items) < 1:
            raise SafelandError(f"scene memory: shrink must be >= 0 and max_items >= 1, got {shrink}, {max_items}")
        if half_life is not None and not float(half_life) > 0:
            raise SafelandError(f"scene memory: half_life must be > 0 (or None), got {half_life}")
        if sigma_prior_count is not None and not float(sigma_prior_count) > 0:
            raise SafelandError(f"scene memory: sigma_prior_count must be > 0 (or None), got {sigma_prior_count}")
        self.half_life = None if half_life is None else float(half_life)
        self.sigma_prior_count = None if sigma_prior_count is None else float(sigma_prior_count)
        self.speed_groups_m_s = tuple(float(x) for x in speed_groups_m_s)
        if not (np.isfinite(self.speed_groups_m_s).all() and np.all(np.diff(self.speed_groups_m_s) > 0)
                and all(x > 0 for x in self.speed_groups_m_s)):
            raise SafelandError(f"scene memory: speed_groups_m_s must be increasing speeds > 0 (m/s), got "
                                f"{speed_groups_m_s}")
        self.radius_m, self.velocity_m_s, self.shrink = radius_m, velocity_m_s, shrink
        self.max_items, self.dt_s = int(max_items), float(dt_s)
        self.candidates = [(r, v, k) for r in radius_m for v in velocity_m_s for k in shrink]
        if len(self.candidates) > 1:
            self.candidates.append(None)  # no correction: the memory may also learn to keep out of the way
        if start is None:
            start = DEFAULT_START if DEFAULT_START in self.candidates else (max(radius_m), max(velocity_m_s),
                                                                             max(shrink))
        start = tuple(float(x) for x in start)
        if start not in self.candidates:
            raise SafelandError(f"scene memory: start {start} is not one of the candidate settings "
                                f"(radius_m x velocity_m_s x shrink)")
        self._start = self.candidates.index(start)
        groups = len(self.speed_groups_m_s) + 1
        self.score = np.zeros((groups, len(self.candidates)))  # per speed group and candidate: summed ADE (m)
        self.scored_by_group = np.zeros(groups, np.int64)
        self._sq_err = None  # (groups, C, P) each candidate's squared errors (m^2) per step, decayed like score
        self._weight = np.zeros(groups)  # scored forecasts per group, decayed like score
        self._last = self._vel = self._err = None  # (M, 2) last positions, (M, 2) velocities, (M, P, 2) errors

    def __len__(self) -> int:
        return 0 if self._last is None else len(self._last)

    @property
    def scored(self) -> int:
        """How many forecasts have scored the candidates."""
        return int(self.scored_by_group.sum())

    def settings(self) -> dict:
        """The constructor's arguments (a fresh memory with the same settings: `SceneMemory(**settings())`)."""
        return {"radius_m": list(self.radius_m), "velocity_m_s": list(self.velocity_m_s), "shrink": list(self.shrink),
                "max_items": self.max_items, "dt_s": self.dt_s, "start": list(self.candidates[self._start]),
                "half_life": self.half_life, "speed_groups_m_s": list(self.speed_groups_m_s),
                "sigma_prior_count": self.sigma_prior_count}

    def leader(self, speed_m_s: float | None = None) -> dict | None:
        """The candidate `correct` uses now for an agent last seen at this speed: {radius_m, velocity_m_s,
        shrink}, or None for no correction. speed_m_s may be left out with one speed group or one setting."""
        if speed_m_s is None and len(self.score) > 1 and len(self.candidates) > 1:
            raise SafelandError("scene memory: this memory chooses per speed group; give leader(speed_m_s=...) "
                                "or use leaders()")
        group = 0 if speed_m_s is None else int(np.searchsorted(self.speed_groups_m_s, float(speed_m_s),
                                                                side="right"))
        return self._named(self._leader(group))

    def leaders(self) -> list[dict]:
        """Per speed group: {"speed_m_s": [from, to (None = no limit)], "setting": `leader`'s dict or None,
        "scored": forecasts scored in the group}."""
        edges = (0.0,) + self.speed_groups_m_s + (None,)
        return [{"speed_m_s": [edges[g], edges[g + 1]], "setting": self._named(self._leader(g)),
                 "scored": int(self.scored_by_group[g])} for g in range(len(self.score))]

    def _named(self, i: int) -> dict | None:
        c = self.candidates[i]
        return None if c is None else dict(zip(("radius_m", "velocity_m_s", "shrink"), c))

    def _leader(self, group: int) -> int:
        """The group's lowest score; among equals (e.g. before anything was scored) the start."""
        score = self.score[group]
        tied = np.flatnonzero(score <= score.min() + 1e-9)
        return self._start if self._start in tied else int(tied[0])

    def _leading(self) -> np.ndarray:
        """(groups,) the candidate each speed group uses now."""
        return np.array([self._leader(g) for g in range(len(self.score))])

    def _last_state(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return obs[:, -1], (obs[:, -1] - obs[:, -2]) / self.dt_s

    def _speed_group(self, obs: np.ndarray) -> np.ndarray:
        """(N,) index of each track's speed group (unknown speeds: the first, they get no correction anyway)."""
        speed = np.linalg.norm(self._last_state(obs)[1], axis=-1)
        return np.searchsorted(self.speed_groups_m_s, np.nan_to_num(speed, nan=0.0), side="right")

    def update(self, obs: np.ndarray, pred: np.ndarray, future: np.ndarray,
               candidates: np.ndarray | None = None) -> None:
        """Remember forecasts whose future has happened: observed tracks (N, T, 2), the forecasts made from
        them (N, P, 2) and what the agents then did (N, P, 2), metres. `candidates` (C, N, P, 2): what each
        candidate setting forecast for them at the time (`correct(..., candidates=True)`); they score the
        candidates, without them the choice does not learn."""
        obs, pred, future = (np.asarray(a, np.float64) for a in (obs, pred, future))
        if obs.ndim != 3 or obs.shape[1] < 2 or pred.shape != future.shape or len(pred) != len(obs):
            raise SafelandError(f"scene memory: update needs obs (N, T>=2, 2) and pred, future (N, P, 2) alike, "
                                f"got {obs.shape}, {pred.shape}, {future.shape}")
        if self._err is not None and pred.shape[1:] != self._err.shape[1:]:
            raise SafelandError(f"scene memory: forecasts of {pred.shape[1]} steps, but it holds "
                                f"{self._err.shape[1]}-step ones")
        if candidates is not None:
            candidates = np.asarray(candidates, np.float64)
            if candidates.shape != (len(self.candidates),) + pred.shape:
                raise SafelandError(f"scene memory: candidates must be ({len(self.candidates)}, N, P, 2) for "
                                    f"forecasts {pred.shape}, got {candidates.shape}")
            ok = np.isfinite(candidates - future).all(axis=(0, 2, 3))
            sq = ((candidates[:, ok] - future[ok]) ** 2).sum(-1)  # (C, n, P) squared errors, m^2
            ade = np.sqrt(sq).mean(-1)  # (C, n)
            if self._sq_err is None:
                self._sq_err = np.zeros((len(self.score), len(self.candidates), pred.shape[1]))
            group = self._speed_group(obs[ok])
            for g in np.unique(group):
                n = int((group == g).sum())
                if self.half_life is not None:
                    keep = 0.5 ** (n / self.half_life)
                    self.score[g] *= keep
                    self._sq_err[g] *= keep
                    self._weight[g] *= keep
                self.score[g] += ade[:, group == g].sum(1)
                self._sq_err[g] += sq[:, group == g].sum(1)
                self._weight[g] += n
                self.scored_by_group[g] += n
        ok = np.isfinite(obs[:, -2:]).all(axis=(1, 2)) & np.isfinite(pred - future).all(axis=(1, 2))
        (last, vel), err = self._last_state(obs[ok]), (future - pred)[ok]
        if self._last is not None:
            last, vel, err = (np.concatenate([old, new]) for old, new in
                              ((self._last, last), (self._vel, vel), (self._err, err)))
        keep = slice(max(0, len(last) - self.max_items), None)
        self._last, self._vel, self._err = last[keep], vel[keep], err[keep]

    def correct(self, obs: np.ndarray, pred: np.ndarray, candidates: bool = False):
        """Forecasts (N, P, 2) made from observed tracks (N, T, 2), plus the remembered errors of agents that
        were near and moving alike, by the setting leading in each track's speed group (unchanged while the
        memory is empty). With `candidates=True` returns (corrected, every candidate's forecasts (C, N, P, 2))
        for `update`."""
        obs, pred = np.asarray(obs, np.float64), np.asarray(pred, np.float64)
        if obs.ndim != 3 or obs.shape[1] < 2 or pred.ndim != 3 or len(pred) != len(obs):
            raise SafelandError(f"scene memory: correct needs obs (N, T>=2, 2) and pred (N, P, 2), "
                                f"got {obs.shape}, {pred.shape}")
        if len(self) and pred.shape[1:] != self._err.shape[1:]:
            raise SafelandError(f"scene memory: forecasts of {pred.shape[1]} steps, but it holds "
                                f"{self._err.shape[1]}-step ones")
        if not len(self) or not len(pred):
            every = np.broadcast_to(pred, (len(self.candidates),) + pred.shape).copy()
        else:
            every = self._every_candidate(obs, pred)
        out = every[self._leading()[self._speed_group(obs)], np.arange(len(pred))]
        return (out, every) if candidates else out

    def sigma(self, obs: np.ndarray, prior) -> np.ndarray | None:
        """Per-track, per-step, per-axis error std (N, P), metres, for the corrected forecasts of observed tracks
        (N, T, 2): the forecaster's own sigma (`prior`: (P,) or (N, P) metres, e.g. `Forecast.sigma` times
        metres per unit) blended with the errors the leading setting has made in each track's speed group,

            sigma^2 = (k * prior^2 + sum |error|^2 / 2) / (k + n),    k = sigma_prior_count, n = scored forecasts

        (older ones counting less, as in the scores). None when `prior` is None."""
        if prior is None:
            return None
        obs, prior = np.asarray(obs, np.float64), np.asarray(prior, np.float64)
        if prior.ndim not in (1, 2) or (prior.ndim == 2 and len(prior) != len(obs)):
            raise SafelandError(f"scene memory: sigma needs a prior of shape (P,) or (N, P) for {len(obs)} tracks, "
                                f"got {prior.shape}")
        prior = np.broadcast_to(prior, (len(obs), prior.shape[-1]))
        if self.sigma_prior_count is None or self._sq_err is None or not len(obs):
            return prior.copy()
        if prior.shape[1] != self._sq_err.shape[2]:
            raise SafelandError(f"scene memory: sigma of {prior.shape[1]} steps, but it holds "
                                f"{self._sq_err.shape[2]}-step forecasts")
        group = self._speed_group(obs)
        lead = self._leading()[group]
        k = self.sigma_prior_count
        return np.sqrt((k * prior ** 2 + self._sq_err[group, lead] / 2.0) / (k + self._weight[group][:, None]))

    def _every_candidate(self, obs: np.ndarray, pred: np.ndarray) -> np.ndarray:
        last, vel = self._last_state(obs)
        unknown = ~np.isfinite(np.concatenate([last, vel], axis=1)).all(1)  # these tracks get no correction
        last, vel = np.where(unknown[:, None], 0.0, last), np.where(unknown[:, None], 0.0, vel)
        pos2, vel2 = _sq_dist(last, self._last), _sq_dist(vel, self._vel)  # (N, M) each, metres^2, (m/s)^2
        err = self._err.reshape(len(self._err), -1)
        sums = {}
        for r, v in {(c[0], c[1]) for c in self.candidates if c is not None}:
            w = np.exp(-0.5 * (pos2 / r**2 + vel2 / v**2))
            w[unknown] = 0.0
            sums[(r, v)] = (w @ err, w.sum(1)[:, None])
        out = np.empty((len(self.candidates),) + pred.shape)
        for i, c in enumerate(self.candidates):
            if c is None:
                out[i] = pred
                continue
            num, den = sums[(c[0], c[1])]
            out[i] = pred + (num / (den + c[2] + 1e-12)).reshape(pred.shape)
        return out


def _sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances between the rows of a (N, D) and b (M, D), by matrix products."""
    return np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2.0 * a @ b.T, 0.0)


def replay(windows: np.ndarray, pred: np.ndarray, last_frame: np.ndarray, frame_step: int,
           memory: SceneMemory | None = None, obs: int = 8, sigma: np.ndarray | None = None):
    """Scene-memory forecasts for one recording, as a live system would have made them.

    Windows are visited in the order of their last observed frame t; before the forecasts at t are corrected,
    every window whose whole future had happened by t (last future frame <= t) is remembered, and scores
    the candidate settings with what each forecast for it.

    Args:
        windows: (N, obs + P, 2) observed + true future positions, metres.
        pred: (N, P, 2) the forecaster's predictions from the observed part, metres.
        last_frame: (N,) frame id of each window's last observed sample.
        frame_step: frame-id difference between samples.
        memory: the memory to use (default settings if None); it is filled as the replay goes.
        sigma: (N, P) or (P,) the forecaster's sigma, metres: also return the memory's (`SceneMemory.sigma`).

    Returns:
        (N, P, 2) corrected forecasts, in the input order; with `sigma`, (those, (N, P) sigma).
    """
    windows, pred = np.asarray(windows, np.float64), np.asarray(pred, np.float64)
    last_frame = np.asarray(last_frame, np.int64)
    if windows.ndim != 3 or pred.shape != (len(windows), windows.shape[1] - obs, 2) or len(last_frame) != len(pred):
        raise SafelandError(f"scene memory replay: windows (N, obs + P, 2), pred (N, P, 2) and last_frame (N,) "
                            f"must agree, got {windows.shape}, {pred.shape}, {last_frame.shape}")
    memory = SceneMemory() if memory is None else memory  # (an empty memory is falsy: len 0)
    out = pred.copy()
    out_sigma = None if sigma is None else np.broadcast_to(np.asarray(sigma, np.float64), pred.shape[:2]).copy()
    horizon = pred.shape[1] * int(frame_step)  # every window observed at t has seen its future by t + horizon
    by_frame = np.argsort(last_frame, kind="stable")
    frames, starts = np.unique(last_frame[by_frame], return_index=True)
    # Windows not yet learnt from, by last observed frame: their indices and what each candidate forecast for
    # them (kept only until their future has happened: a few frames' worth, not the whole recording).
    pending: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for t, q in zip(frames, np.split(by_frame, starts[1:])):
        done = [f for f in pending if f + horizon <= t]  # in time order (dicts keep insertion order)
        if done:
            j = np.concatenate([pending[f][0] for f in done])
            every = np.concatenate([pending.pop(f)[1] for f in done], axis=1)
            memory.update(windows[j, :obs], pred[j], windows[j, obs:], candidates=every)
        if sigma is not None:
            out_sigma[q] = memory.sigma(windows[q, :obs], out_sigma[q])
        out[q], every = memory.correct(windows[q, :obs], pred[q], candidates=True)
        pending[int(t)] = (q, every)
    return out if sigma is None else (out, out_sigma)
