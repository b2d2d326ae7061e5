"""Trajectory forecasting: readers, the constant-velocity baseline, the thesis' seq2seq LSTM, evaluation.

Forecasters share one interface (`Forecaster`): `predict(obs (N, T_obs, 2)) -> Forecast(mean (N, T_pred, 2),
sigma)`.
The seq2seq network (and its shipped weights) works in metres at 2.5 fps; see docs/forecast.md.

May import: the base modules, `models` and the earlier stages (`egomotion`, `detect`, `track`).
"""

from safeland.dynamic.forecast.data import (TrackSet, load_windows, read_eth_ucy, read_mot_tracks, read_sdd, read_sdd_scales,
                                    window_rows, windows)
from safeland.dynamic.forecast.predictors import (ConstantVelocity, Forecast, Forecaster, ade_fde, extrapolate_history,
                                          residual_sigma)

__all__ = ["TrackSet", "load_windows", "read_eth_ucy", "read_mot_tracks", "read_sdd", "read_sdd_scales", "window_rows",
           "windows", "ConstantVelocity", "Forecast", "Forecaster", "ade_fde", "extrapolate_history", "residual_sigma",
           "load_predictor"]


def load_predictor(path=None, standing_m_s: float | None = None):
    """Seq2seq predictor from a checkpoint (default: the shipped weights); imports torch lazily.
    `standing_m_s`: see `safeland.dynamic.forecast.seq2seq.Seq2SeqPredictor` (None = its default)."""
    from safeland.dynamic.forecast.seq2seq import load_predictor as _load

    return _load(path) if standing_m_s is None else _load(path, standing_m_s=standing_m_s)
