"""Forecasting by agent class: each track is forecast by the forecaster of its class, chosen at run time by the
detector's class name (`safeland.dynamic.detect`: person, two_wheeler, vehicle, large_vehicle).

    from safeland.dynamic.forecast.classes import load_class_forecaster
    fc = load_class_forecaster()                     # shipped: default network + shipped per-class networks
    fc.predict(obs, gsd_m=0.05, classes=["person", "two_wheeler"])   # one row per track, as any Forecaster

A class without a forecaster of its own (and a class name nobody knows) gets the default forecaster. The
per-class networks are ordinary forecaster checkpoints (`safeland train` with `task: forecast`, e.g.
configs/forecast_biker.yaml); which SDD labels a checkpoint was trained on is in its config
(`data.sdd.labels`).

The detector's classes and the Stanford Drone labels they stand for (what each class's forecaster is trained and
measured on):

| detector class | SDD labels |
|---|---|
| person | Pedestrian |
| two_wheeler | Biker, Skater |
| vehicle | Car, Cart |
| large_vehicle | Bus, Car |

An SDD label is also accepted as a class name (Biker -> two_wheeler, Bus -> large_vehicle, ...), so that a
benchmark on SDD tracks dispatches as the video pipeline does.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError
from safeland.io import WEIGHTS_DIR
from safeland.dynamic.forecast.predictors import Forecast, check_obs

DETECTOR_CLASSES_SDD = {"person": ("Pedestrian",), "two_wheeler": ("Biker", "Skater"), "vehicle": ("Car", "Cart"),
                        "large_vehicle": ("Bus", "Car")}
# an SDD label -> the detector class whose forecaster forecasts it (Car: a car is a `vehicle` to the detector)
SDD_DETECTOR_CLASS = {"Pedestrian": "person", "Biker": "two_wheeler", "Skater": "two_wheeler", "Cart": "vehicle",
                      "Car": "vehicle", "Bus": "large_vehicle"}
WEIGHTS = WEIGHTS_DIR
# The shipped per-class forecasters (detector class -> checkpoint); classes not listed use the default
# forecaster. Only classes whose own network beat the default on the SDD validation videos are here
# (docs/forecast.md, "Forecasts by class").
SHIPPED_CLASS_WEIGHTS = {"two_wheeler": WEIGHTS / "forecast_biker.pt"}


def detector_class(name: str) -> str:
    """The detector class a class name stands for: itself, or the detector class of an SDD label."""
    return SDD_DETECTOR_CLASS.get(str(name), str(name))


class ClassForecaster:
    """A `Forecaster` that forecasts each track with the forecaster of its class.

    Args:
        default: the forecaster of every class without one of its own (a seq2seq predictor).
        by_class: detector class name -> forecaster (seq2seq predictors of the same window and neighbour
            history as `default`).

    `predict(obs, gsd_m, neighbours=..., classes=...)` takes the arguments of `Seq2SeqPredictor.predict` and the
    class name of every track (None = all default); each forecaster is called once, on its tracks. Its sigma is
    (N, pred_len): each track's row from its forecaster (0 where that one has none), or None if none has any.
    """

    name = "seq2seq"  # takes gsd_m and neighbours as the seq2seq predictor does

    def __init__(self, default, by_class: dict | None = None):
        self.default = default
        self.by_class = {}
        for cls, fc in (by_class or {}).items():
            if cls not in DETECTOR_CLASSES_SDD:
                raise SafelandError(f"class forecaster for {cls!r}: not a detector class; use one of "
                                    f"{', '.join(DETECTOR_CLASSES_SDD)}")
            if (fc.obs_len, fc.pred_len) != (default.obs_len, default.pred_len) or \
                    fc.neighbour_history != default.neighbour_history:
                raise SafelandError(f"class forecaster for {cls!r} ({fc.info.get('path', 'given')}): its window "
                                    f"{fc.obs_len} -> {fc.pred_len} or neighbour history differs from the default "
                                    f"forecaster's {default.obs_len} -> {default.pred_len}")
            self.by_class[cls] = fc
        self.obs_len, self.pred_len = default.obs_len, default.pred_len
        self.neighbours = max([default.neighbours] + [f.neighbours for f in self.by_class.values()])
        self.neighbour_history = default.neighbour_history

    def forecaster_for(self, name: str | None):
        """The forecaster of a class name (an unknown name or None: the default)."""
        return self.by_class.get(detector_class(name), self.default) if name is not None else self.default

    def predict(self, obs: np.ndarray, gsd_m: float | np.ndarray = 1.0, pred_len: int | None = None,
                neighbours: np.ndarray | None = None, classes=None) -> Forecast:
        obs = check_obs(obs)
        n = len(obs)
        names = [None] * n if classes is None else list(classes)
        if len(names) != n:
            raise SafelandError(f"class forecaster: {len(names)} class names for {n} tracks")
        chosen = [self.forecaster_for(c) for c in names]
        steps = self.pred_len if pred_len is None else int(pred_len)
        mean = np.zeros((n, steps, 2))
        sigma = None
        scale = np.broadcast_to(np.asarray(gsd_m, np.float64), (n,))
        for fc in {id(f): f for f in chosen}.values():
            rows = np.array([f is fc for f in chosen])
            nb = None if neighbours is None else np.asarray(neighbours)[rows]
            part = fc.predict(obs[rows], gsd_m=scale[rows], pred_len=pred_len, neighbours=nb)
            mean[rows] = part.mean
            if part.sigma is not None:
                if sigma is None:  # rows of a forecaster without sigma get 0 (no widening), as VideoSafety does
                    sigma = np.zeros((n, steps))
                sigma[rows] = np.broadcast_to(part.sigma, (int(rows.sum()), steps))
        return Forecast(mean=mean, sigma=sigma)


def load_class_forecaster(default: str | os.PathLike | None = None,
                          by_class: dict | None = None, shipped: bool = True) -> ClassForecaster:
    """A `ClassForecaster` from checkpoints.

    Args:
        default: the default forecaster's checkpoint (None: the shipped `forecast_seq2seq.pt`).
        by_class: detector class -> checkpoint path, or None to give that class the default forecaster; these
            replace or add to the shipped ones.
        shipped: start from the shipped per-class forecasters (`SHIPPED_CLASS_WEIGHTS`, those present).
    """
    from safeland.dynamic.forecast.seq2seq import load_predictor

    paths = {c: p for c, p in SHIPPED_CLASS_WEIGHTS.items() if Path(p).is_file()} if shipped else {}
    for cls, path in (by_class or {}).items():
        cls = detector_class(cls)
        if cls not in DETECTOR_CLASSES_SDD:
            raise SafelandError(f"class forecaster for {cls!r}: not a detector class; use one of "
                                f"{', '.join(DETECTOR_CLASSES_SDD)}")
        if path is None or str(path) == "default":
            paths.pop(cls, None)
        else:
            paths[cls] = path
    return ClassForecaster(load_predictor(default), {c: load_predictor(p) for c, p in paths.items()})


def parse_class_forecasters(items: list[str] | None, what: str = "class forecaster") -> dict:
    """CLASS=PATH strings (PATH 'default' = the default forecaster for that class) -> {class: path or None}."""
    out = {}
    for item in items or []:
        cls, sep, path = str(item).partition("=")
        if not sep or not cls or not path:
            raise SafelandError(f"{what} {item!r}: give CLASS=CHECKPOINT (e.g. two_wheeler=runs/forecast/biker/"
                                f"model.pt, or two_wheeler=default)")
        cls = detector_class(cls)
        if cls not in DETECTOR_CLASSES_SDD:
            raise SafelandError(f"{what} {item!r}: {cls!r} is not a detector class; use one of "
                                f"{', '.join(DETECTOR_CLASSES_SDD)}")
        if path != "default" and not Path(path).is_file():
            raise SafelandError(f"{what} {item!r}: {path} is not a file; give a forecaster checkpoint "
                                "(safeland train with task: forecast) or 'default'")
        out[cls] = None if path == "default" else path
    return out


__all__ = ["ClassForecaster", "load_class_forecaster", "parse_class_forecasters", "detector_class",
           "DETECTOR_CLASSES_SDD", "SDD_DETECTOR_CLASS", "SHIPPED_CLASS_WEIGHTS"]
