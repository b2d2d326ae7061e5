"""Live forecasting from a tracker's output, one call per sampled frame, with the scene memory learning as it goes.

    from safeland.dynamic.forecast.live import LiveForecaster
    live = LiveForecaster(gsd_m=0.05, frame_step=12)      # shipped seq2seq, scene memory on
    for frame, ids, xy in tracker_output:                       # every 12th video frame (2.5 fps at 30 fps)
        fc = live.update(frame, ids, xy)                        # Forecast: mean (N, 12, 2), sigma, in xy's units

It keeps each track's recent past, feeds the forecaster the other tracks of the frame as neighbours, corrects
the forecasts with a `SceneMemory`, and hands the memory every forecast (made from a full history) once its
future has been seen, with what each of the memory's candidate settings forecast for it (their scores pick the
setting it uses). Everything it keeps is in one ground-fixed frame. Under a moving camera, pass the
ego-motion of each frame (`safeland.dynamic.egomotion.EgoMotion`):

    motion = ego.update(image, mask)                            # a CameraMotion
    fc = live.update(frame, ids, centres_px, H_ref_to_cur=motion.H_ref_to_cur, reference_index=motion.reference_index)

Positions are then mapped into the reference frame, forecast there, and the forecasts mapped back into the
current image; when the ego-motion starts a new reference (an unreliable estimate), what was kept in the old
one can no longer be placed, so the tracks' past, the pending forecasts and the memory start afresh.
"""

from __future__ import annotations

import os

import numpy as np

from safeland.dynamic.egomotion import map_points
from safeland.errors import SafelandError
from safeland.dynamic.forecast.data import TrackSet, neighbour_states
from safeland.dynamic.forecast.memory import SceneMemory
from safeland.dynamic.forecast.predictors import Forecast, extrapolate_history


class LiveForecaster:
    """Forecasts for the tracks of each new frame.

    Args:
        predictor: a forecaster with `predict`, or the path of a seq2seq checkpoint (default: the shipped seq2seq
            ensemble); the seq2seq model gets `gsd_m` and the neighbours, others (constant velocity) only the tracks.
            A forecaster by class (`safeland.dynamic.forecast.classes.ClassForecaster`) also gets each track's class
            name (`update(..., classes=...)`).
        memory: True = a `SceneMemory` with its defaults, a `SceneMemory` to use, or None = no memory.
        gsd_m: metres per unit of the positions given (1.0 = metres).
        frame_step: frame-id difference between successive calls (one sample; 0.4 s at the models' 2.5 fps).
    """

    def __init__(self, predictor=None, memory: SceneMemory | bool | None = True, gsd_m: float = 1.0,
                 frame_step: int = 1):
        if predictor is None or isinstance(predictor, (str, os.PathLike)):
            from safeland.dynamic.forecast.seq2seq import load_predictor

            predictor = load_predictor(predictor)
        if not (np.isfinite(gsd_m) and gsd_m > 0) or int(frame_step) < 1:
            raise SafelandError(f"live forecaster: gsd_m must be > 0 and frame_step >= 1, got {gsd_m}, "
                                f"{frame_step}")
        self.predictor = predictor
        self.memory = SceneMemory() if memory is True else (memory or None)
        self.gsd_m, self.frame_step = float(gsd_m), int(frame_step)
        self.obs_len = int(getattr(predictor, "obs_len", 8))
        self.pred_len = int(predictor.pred_len)
        self.frame: int | None = None
        self.reference_index: int | None = None
        self._seen: dict[int, dict[int, np.ndarray]] = {}  # track id -> {frame: position}
        # (frame, id, obs m, forecast m, what each of the memory's candidate settings forecast, m)
        self._pending: list[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]] = []

    def update(self, frame: int, ids, xy, H_ref_to_cur: np.ndarray | None = None,
               reference_index: int = 0, classes=None) -> Forecast:
        """The tracks seen at `frame` (ids (N,), positions (N, 2)) -> their forecasts, rows in the same order.

        With `H_ref_to_cur` (3, 3), `xy` are current-image positions and the forecasts come back in the current
        image; `reference_index` names the reference frame (a new one clears what was kept in the old).
        `classes`: (N,) the tracks' class names (the detector's), for a forecaster by class; None = unknown
        (the default forecaster for every track)."""
        if reference_index != self.reference_index:
            if self.reference_index is not None:
                self._restart()
            self.reference_index = reference_index
        if H_ref_to_cur is not None:
            H = np.asarray(H_ref_to_cur, dtype=np.float64)
            if H.shape != (3, 3) or not np.isfinite(H).all() or abs(np.linalg.det(H)) < 1e-12:
                raise SafelandError(f"live forecaster: H_ref_to_cur must be an invertible 3x3 homography, got {H}")
            fc = self.update(frame, ids, map_points(np.linalg.inv(H), np.asarray(xy, np.float64).reshape(-1, 2)),
                             reference_index=reference_index, classes=classes)
            mean = map_points(H, fc.mean.reshape(-1, 2)).reshape(fc.mean.shape)
            return Forecast(mean=mean, sigma=fc.sigma)  # sigma stays in reference-frame units
        frame = int(frame)
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2) if len(ids) else np.zeros((0, 2))
        if self.frame is not None and frame <= self.frame:
            raise SafelandError(f"live forecaster: frame {frame} is not after the previous frame {self.frame}")
        if len(xy) != len(ids) or len(np.unique(ids)) != len(ids) or not np.isfinite(xy).all():
            raise SafelandError(f"live forecaster: frame {frame} needs unique ids (N,) and finite positions (N, 2), "
                                f"got {len(ids)} ids and {xy.shape} positions")
        self.frame = frame
        for i, p in zip(ids, xy):
            self._seen.setdefault(int(i), {})[frame] = p
        self._learn(frame)
        self._forget(frame)
        if not len(ids):
            return Forecast(mean=np.zeros((0, self.pred_len, 2)), sigma=None)
        hist = [self._history(int(i), frame) for i in ids]
        obs = np.stack([extrapolate_history(h, self.obs_len) for h in hist])
        if classes is not None and len(classes) != len(ids):
            raise SafelandError(f"live forecaster: frame {frame} has {len(ids)} tracks but {len(classes)} class names")
        if getattr(self.predictor, "name", "") == "seq2seq":
            nb = self._neighbours(frame, ids) if self.predictor.neighbours > 0 else None
            by_class = {"classes": classes} if hasattr(self.predictor, "by_class") else {}
            fc = self.predictor.predict(obs, gsd_m=self.gsd_m, neighbours=nb, **by_class)
        else:
            fc = self.predictor.predict(obs)
        if self.memory is None:
            return fc
        s = self.gsd_m
        corrected, every = self.memory.correct(obs * s, fc.mean * s, candidates=True)
        for k, (i, h, o, p) in enumerate(zip(ids, hist, obs, fc.mean)):
            if len(h) == self.obs_len:  # remembered only when made from a full history, as in `replay`
                self._pending.append((frame, int(i), o * s, p * s, every[:, k]))
        sigma = self.memory.sigma(obs * s, None if fc.sigma is None else fc.sigma * s)  # re-calibrated here
        return Forecast(mean=corrected / s, sigma=None if sigma is None else sigma / s)

    def _restart(self) -> None:
        """Forget every position, pending forecast and memory (they were kept in a reference now lost)."""
        self._seen.clear()
        self._pending.clear()
        if self.memory is not None:
            self.memory = SceneMemory(**self.memory.settings())

    def _history(self, track: int, frame: int) -> np.ndarray:
        """The track's consecutive samples up to `frame` (at most obs_len), oldest first."""
        seen, out = self._seen[track], []
        for j in range(self.obs_len):
            p = seen.get(frame - j * self.frame_step)
            if p is None:
                break
            out.append(p)
        return np.array(out[::-1])

    def _neighbours(self, frame: int, ids: np.ndarray) -> np.ndarray:
        """Neighbour states of each track, as `neighbour_states` gives them for recorded data."""
        hist = int(getattr(self.predictor, "neighbour_history", 1))
        frames = {frame - j * self.frame_step for j in range(hist + 1)}
        rows = [(f, t, p) for t, seen in self._seen.items() for f, p in seen.items() if f in frames]
        ts = TrackSet(frame=np.array([r[0] for r in rows], np.int64), track=np.array([r[1] for r in rows], np.int64),
                      xy=np.array([r[2] for r in rows], np.float64).reshape(-1, 2), frame_step=self.frame_step,
                      unit="live", m_per_unit=self.gsd_m, source="live")
        return neighbour_states(ts, np.full(len(ids), frame), ids, self.predictor.neighbours, history=hist)

    def _learn(self, frame: int) -> None:
        """Hand the memory the forecasts whose future has now been seen in full."""
        due = [e for e in self._pending if e[0] + self.pred_len * self.frame_step <= frame]
        if not due:
            return
        self._pending = [e for e in self._pending if e[0] + self.pred_len * self.frame_step > frame]
        obs, pred, truth, every = [], [], [], []
        for made, track, o, p, c in due:
            seen = self._seen.get(track, {})
            fut = [seen.get(made + k * self.frame_step) for k in range(1, self.pred_len + 1)]
            if all(f is not None for f in fut):
                obs.append(o)
                pred.append(p)
                truth.append(np.array(fut) * self.gsd_m)
                every.append(c)
        if obs:
            self.memory.update(np.stack(obs), np.stack(pred), np.stack(truth), candidates=np.stack(every, axis=1))

    def _forget(self, frame: int) -> None:
        """Drop positions older than any pending forecast or history can need."""
        oldest = frame - (self.obs_len + self.pred_len) * self.frame_step
        for track in list(self._seen):
            seen = self._seen[track]
            for f in [f for f in seen if f < oldest]:
                del seen[f]
            if not seen:
                del self._seen[track]
