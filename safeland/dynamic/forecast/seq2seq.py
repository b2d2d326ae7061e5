"""The trajectory forecaster of the thesis (Eq. 5.1-5.3) as a `Forecaster`: tracks in data units -> `Forecast`.

The network itself (a seq2seq LSTM encoder-decoder with additive attention, optionally social) is
`safeland.models.seq2seq`; this module turns tracks into its inputs, its outputs into positions with calibrated
sigma, and reads forecaster checkpoints (`load_predictor`, default: the shipped ensemble).
"""

from __future__ import annotations

import os

import numpy as np
import torch

from safeland.errors import SafelandError
from safeland.io import WEIGHTS_DIR
from safeland.dynamic.forecast.predictors import Forecast, check_obs, extrapolate_history, speed_bins
from safeland.models.checkpoint import model_from_checkpoint, read_checkpoint
from safeland.models.seq2seq import (ENSEMBLE_NAME, MODEL_DEFAULTS, MODEL_KEYS, MODEL_NAME, Seq2SeqAttention,
                                     Seq2SeqEnsemble, neighbour_width)

DEFAULT_WEIGHTS = WEIGHTS_DIR / "forecast_seq2seq.pt"
# Tracks slower than this at their last observed step are forecast by constant velocity: the network, trained
# mostly on walkers, lets standing agents drift. Chosen on the ETH/UCY leave-one-out and SDD validation
# windows (docs/forecast.md, "Standing agents").
STANDING_M_S = 0.1
STEP_S = 0.4  # the network's time step (2.5 fps)


class Seq2SeqPredictor:
    """A `Forecaster` around the network: numpy in data units -> `Forecast`, with calibrated per-step sigma.

    The network (one `Seq2SeqAttention` or a `Seq2SeqEnsemble`) works in metres. `gsd_m` converts other
    units (SDD pixels: the video's scale) on the way in and out; the default 1.0 treats inputs as metres. `predict` keeps the last `obs_len` steps of longer
    histories and pads shorter ones with `extrapolate_history`; `predict_histories` takes tracks of different
    lengths.

    Attributes:
        model: the network (eval mode).
        obs_len, pred_len: trained window.
        standing_m_s: tracks slower than this at their last observed step get the constant-velocity forecast
            (`STANDING_M_S`; 0 = the network for every track).
        sigma_m: float64 (pred_len,) per-step, per-axis error std in metres from validation residuals.
        sigma_m_by_speed: float64 (B, pred_len) the same per bin of the last observed speed, or None (older
            checkpoints); bins split at `sigma_speed_edges_m` (metres per step).
    """

    name = "seq2seq"

    def __init__(self, model: Seq2SeqAttention, obs_len: int, pred_len: int, sigma_m: np.ndarray | None = None,
                 info: dict | None = None, sigma_m_by_speed: np.ndarray | None = None,
                 sigma_speed_edges_m: np.ndarray | None = None, standing_m_s: float = STANDING_M_S):
        if not (np.isfinite(standing_m_s) and standing_m_s >= 0):
            raise SafelandError(f"standing_m_s must be >= 0 m/s (0 = the network for every track), got {standing_m_s}")
        self.standing_m_s = float(standing_m_s)
        self.model = model.eval()
        self.obs_len, self.pred_len = int(obs_len), int(pred_len)
        self.sigma_m = None if sigma_m is None else np.asarray(sigma_m, dtype=np.float64)
        self.sigma_m_by_speed = None if sigma_m_by_speed is None else np.asarray(sigma_m_by_speed, dtype=np.float64)
        self.sigma_speed_edges_m = None if sigma_speed_edges_m is None else np.asarray(sigma_speed_edges_m,
                                                                                     dtype=np.float64)
        if (self.sigma_m_by_speed is None) != (self.sigma_speed_edges_m is None) or (
                self.sigma_m_by_speed is not None and len(self.sigma_m_by_speed) != len(self.sigma_speed_edges_m) + 1):
            raise SafelandError("sigma_m_by_speed needs one row per speed bin: len(sigma_speed_edges_m) + 1")
        self.info = info or {}

    @property
    def neighbours(self) -> int:
        """How many other agents the network looks at (0 = the thesis model, which sees one track)."""
        return int(getattr(self.model, "neighbours", 0))

    @property
    def neighbour_history(self) -> int:
        """Displacements per neighbour the network reads (1 = current velocity only)."""
        return int(getattr(self.model, "neighbour_history", 1))

    @torch.no_grad()
    def predict(self, obs: np.ndarray, gsd_m: float | np.ndarray = 1.0, pred_len: int | None = None,
                batch_size: int = 4096, neighbours: np.ndarray | None = None) -> Forecast:
        """Forecast from observations.

        Args:
            obs: float (N, T_obs, 2) in data units, T_obs >= 2 (longer histories keep the last obs_len,
                shorter ones are extrapolated backwards at their mean velocity).
            gsd_m: metres per data unit, scalar or (N,).
            pred_len: steps to predict (default: the trained horizon; at most that, because sigma is
                calibrated per step).
            neighbours: float (N, K, 4) the other agents at the last observed step, [x, y, vx, vy] in data
                units (absolute positions, velocity per step; NaN rows = absent), any K and order (the
                nearest `self.neighbours` are used); a model with `neighbour_history` H > 1 needs
                (N, K, 2 + 2H), the earlier displacements after [vx, vy] (`neighbour_states(...,
                history=H)`); extra columns are ignored. Only a social model (`neighbours` > 0) reads it;
                None = nobody around.

        Returns:
            Forecast with mean (N, pred_len, 2) in data units and sigma in data units: (N, pred_len), each
            track's row for its last observed speed, when the checkpoint has a speed-conditioned sigma;
            otherwise (pred_len,), or (N, pred_len) when the tracks have different scales.
        """
        obs = check_obs(obs)
        pred_len = self.pred_len if pred_len is None else int(pred_len)
        if not 1 <= pred_len <= self.pred_len:
            raise SafelandError(f"pred_len {pred_len}: this model was trained for {self.pred_len} steps; "
                                f"ask for 1..{self.pred_len} or train a model for {pred_len} steps")
        if obs.shape[1] > self.obs_len:
            obs = obs[:, -self.obs_len:]
        elif obs.shape[1] < self.obs_len:  # the network was trained on obs_len steps: pad the past
            obs = np.stack([extrapolate_history(o, self.obs_len) for o in obs])
        s = np.broadcast_to(np.asarray(gsd_m, dtype=np.float64), (obs.shape[0],))
        if not (np.isfinite(s).all() and (s > 0).all()):
            raise SafelandError("the metres-per-unit scale must be positive and known for every track")
        last = obs[:, -1:, :]
        rel_m = (obs - last) * s[:, None, None]
        nbr_m = None
        if self.neighbours > 0 and neighbours is not None:
            nbr_m = neighbour_input(neighbours, last[:, 0], s, self.neighbours, width=neighbour_width(self.neighbour_history))
        out = []
        for i in range(0, len(rel_m), batch_size):
            x = torch.from_numpy(rel_m[i:i + batch_size].astype(np.float32))
            nb = None if nbr_m is None else torch.from_numpy(nbr_m[i:i + batch_size].astype(np.float32))
            out.append(self.model(x, pred_len, nbr_rel=nb).numpy().astype(np.float64))
        pred_m = np.concatenate(out) if out else np.zeros((0, pred_len, 2))
        if self.standing_m_s > 0 and len(pred_m):
            step_m = -rel_m[:, -2]  # the last observed displacement (rel_m ends at 0)
            still = np.linalg.norm(step_m, axis=1) < self.standing_m_s * STEP_S
            pred_m[still] = step_m[still, None, :] * np.arange(1, pred_len + 1)[None, :, None]
        mean = last + pred_m / s[:, None, None]
        sigma = None
        if self.sigma_m_by_speed is not None:
            rows = self.sigma_m_by_speed[speed_bins(rel_m, self.sigma_speed_edges_m)]
            sigma = rows[:, :pred_len] / s[:, None]
        elif self.sigma_m is not None:
            sig = self.sigma_m[:pred_len]
            # one scale for all tracks -> (pred_len,), else per-track (N, pred_len), in data units
            sigma = sig / s[0] if len(s) and np.all(s == s[0]) else sig[None, :] / s[:, None]
        return Forecast(mean=mean, sigma=sigma)

    def predict_histories(self, histories: list[np.ndarray], gsd_m: float = 1.0,
                          neighbours: np.ndarray | None = None) -> Forecast:
        """Forecast tracks of any length >= 1 (each (T_i, 2)); short ones are extrapolated backwards.
        `neighbours` as in `predict`."""
        if not histories:
            raise SafelandError("no track histories given")
        obs = np.stack([extrapolate_history(h, self.obs_len) for h in histories])
        return self.predict(obs, gsd_m, neighbours=neighbours)


def neighbour_input(neighbours: np.ndarray, last: np.ndarray, gsd_m: np.ndarray, k: int,
                    width: int = neighbour_width(1)) -> np.ndarray:
    """Absolute neighbour states (N, K', >= width) in data units -> the network's (N, k, width) input in metres.

    Positions become relative to each track's last observed point (N, 2); the k nearest are kept, nearest
    first, NaN-padded; columns beyond `width` (2 + 2 x the model's neighbour history) are dropped.
    """
    nb = np.asarray(neighbours, dtype=np.float64)
    if nb.ndim != 3 or nb.shape[0] != len(last) or nb.shape[2] < width:
        what = "[x, y, vx, vy]" if width == 4 else f"[x, y, vx, vy] and {width // 2 - 2} earlier displacement(s)"
        raise SafelandError(f"neighbours must be (N={len(last)}, K, {width}) {what} per track (neighbour_states"
                            f"(..., history={width // 2 - 1})), got shape {nb.shape}")
    nb = nb[..., :width]
    s = np.asarray(gsd_m, dtype=np.float64)[:, None, None]
    rel = np.concatenate([nb[..., :2] - last[:, None, :], nb[..., 2:]], axis=-1) * s
    dist = np.linalg.norm(rel[..., :2], axis=-1)
    dist[~np.isfinite(dist)] = np.inf
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    rel = np.take_along_axis(rel, order[..., None], axis=1)
    rel[~np.isfinite(np.take_along_axis(dist, order, axis=1))] = np.nan
    if rel.shape[1] < k:
        rel = np.concatenate([rel, np.full((len(rel), k - rel.shape[1], width), np.nan)], axis=1)
    return rel


def forecast_extra(ckpt: dict) -> dict:
    """The forecaster's entries of a checkpoint (`extra`: obs_len, pred_len, fps, units, sigma_m, ...).

    Raises:
        SafelandError: the checkpoint holds another kind of model.
    """
    name = (ckpt.get("spec") or {}).get("name")
    if name not in (MODEL_NAME, ENSEMBLE_NAME) or not isinstance(ckpt.get("extra"), dict):
        raise SafelandError(f"{ckpt.get('path', 'checkpoint')}: holds a {name!r} model, not a trajectory forecaster; "
                            f"pass a checkpoint written by `safeland train` with task: forecast")
    return ckpt["extra"]


def model_config(ckpt: dict) -> dict:
    """The network arguments (the config's `model` section, MODEL_KEYS) of a forecaster checkpoint; for an
    ensemble, those its members share."""
    kwargs = ckpt["spec"]["kwargs"]
    kwargs = kwargs["member"] if ckpt["spec"]["name"] == ENSEMBLE_NAME else kwargs
    return {**MODEL_DEFAULTS, **{k: kwargs[k] for k in MODEL_KEYS if k in kwargs}}


def read_forecaster(path: str | os.PathLike | None = None) -> tuple[Seq2SeqAttention | Seq2SeqEnsemble, dict]:
    """(network in eval mode, checkpoint dict) of a forecaster checkpoint (default: the shipped weights), read
    through `safeland.models.checkpoint.read_checkpoint` (weights_only=True; older forecast files converted)."""
    ckpt = read_checkpoint(DEFAULT_WEIGHTS if path is None else path)
    forecast_extra(ckpt)
    return model_from_checkpoint(ckpt), ckpt


def load_predictor(path: str | os.PathLike | None = None, standing_m_s: float = STANDING_M_S) -> Seq2SeqPredictor:
    """Seq2SeqPredictor from a checkpoint (default: the shipped weights); ensembles average their members.
    `standing_m_s`: see `Seq2SeqPredictor` (0 = the network alone, as before the sixth session)."""
    model, ckpt = read_forecaster(path)
    x = forecast_extra(ckpt)
    sigma = x.get("sigma_m")
    n_members = len(model.members) if isinstance(model, Seq2SeqEnsemble) else 1
    return Seq2SeqPredictor(model, x["obs_len"], x["pred_len"], None if sigma is None else np.asarray(sigma),
                            info={"path": ckpt["path"], "epoch": x.get("epoch"), "members": n_members},
                            sigma_m_by_speed=x.get("sigma_m_by_speed"),
                            sigma_speed_edges_m=x.get("sigma_speed_edges_m"), standing_m_s=standing_m_s)


__all__ = ["Seq2SeqPredictor", "load_predictor", "read_forecaster", "forecast_extra", "model_config",
           "neighbour_input", "DEFAULT_WEIGHTS", "STANDING_M_S"]
