"""The thesis' trajectory model: a seq2seq LSTM encoder-decoder with additive attention (Eq. 5.1-5.3).

Encoder (Eq. 5.1): a 2-layer LSTM over the observed steps, each step given as its position relative to the
last observed point and its velocity (displacement per step), both in metres. Decoder (Eq. 5.2): a 2-layer
LSTM fed [y_{t-1}; c_t], where y_{t-1} is the previous predicted (or, with the teacher-forcing ratio, true)
displacement and c_t the attention context. Attention (Eq. 5.3): alpha_t = softmax(v^T tanh(W [h_t; e_i]))
over the encoder outputs e_i, h_t the decoder's top hidden state. The output head predicts the change of
displacement, so a zero output continues at constant velocity; positions are the running sum of
displacements from the last observed point. Dropout 0.3 between LSTM layers; trained with MSE on positions.

Two options go beyond the thesis (both on in the shipped weights): `heading_frame` (predict in each track's
own direction-of-travel frame) and the social input (`neighbours` > 0: the decoder also reads a max-pooled
encoding of the other agents near the track, optionally re-seen from the predicted state at every step).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from torch import nn

from safeland.errors import SafelandError
from safeland.forecast.data import neighbour_width
from safeland.forecast.predictors import Forecast, check_obs, extrapolate_history, speed_bins

# The registered model names (`safeland.models.MODELS`) of a single network and of an ensemble; their
# checkpoints are ordinary safeland checkpoints (safeland.models.checkpoint) with output_kind "trajectory".
MODEL_NAME = "seq2seq-forecast"
ENSEMBLE_NAME = "seq2seq-forecast-ensemble"
# The network arguments (the `model` section of configs and checkpoints) and their defaults: the thesis'
# single-track model. Checkpoints written before a key existed were trained with its default.
MODEL_DEFAULTS = {"hidden": 64, "embed": 32, "layers": 2, "dropout": 0.3, "heading_frame": False, "neighbours": 0,
                  "neighbour_radius_m": None, "social_rollout": False, "neighbour_history": 1}
MODEL_KEYS = tuple(MODEL_DEFAULTS)
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "weights" / "forecast_seq2seq.pt"
# Tracks slower than this at their last observed step are forecast by constant velocity: the network, trained
# mostly on walkers, lets standing agents drift. Chosen on the ETH/UCY leave-one-out and SDD validation
# windows (docs/forecast.md, "Standing agents").
STANDING_M_S = 0.1
STEP_S = 0.4  # the network's time step (2.5 fps)


def obs_features(obs_rel: torch.Tensor) -> torch.Tensor:
    """Encoder inputs from positions relative to the last observed point.

    Args:
        obs_rel: float32 (B, T_obs, 2) metres, last step = (0, 0).

    Returns:
        float32 (B, T_obs, 4): relative position and velocity (first step's velocity copies the second's).
    """
    vel = obs_rel[:, 1:] - obs_rel[:, :-1]
    vel = torch.cat([vel[:, :1], vel], dim=1)
    return torch.cat([obs_rel, vel], dim=-1)


class Seq2SeqAttention(nn.Module):
    """2-layer LSTM encoder-decoder with additive attention.

    Args:
        hidden: LSTM hidden size (encoder and decoder).
        embed: size of the linear input embeddings.
        layers: LSTM layers in encoder and decoder.
        dropout: dropout between LSTM layers.
        heading_frame: if True, every track is rotated so that its observed direction of travel (first to
            last observed point) is +x before the network sees it, and the prediction is rotated back. The
            model is then exactly rotation-invariant and need not learn each heading (a choice beyond the
            thesis, which relies on rotation augmentation alone).
        neighbours: if > 0, the model also sees the other agents present at the last observed step (up to
            this many, nearest first: relative position and velocity), encoded per agent by a small MLP and
            max-pooled into one social vector that the decoder reads at every step (beyond the thesis, whose
            model sees one track; the pooling follows PointNet / Social-GAN). 0 = the thesis model.
        neighbour_radius_m: neighbours farther than this (metres, at the last observed step) are ignored;
            None = no limit. A limit keeps the network from reading the layout of a whole scene (parked
            vehicles, other groups) and memorising it.
        social_rollout: if True, the social vector is recomputed at every decoder step from where the
            neighbours will be if they keep their velocity, relative to the agent's current predicted
            position and velocity (who is about to be in the way); if False, it is computed once from the
            last observed step.
        neighbour_history: displacements per neighbour the social MLP reads, newest first (1 = its current
            velocity; more = its recent past track as well).
    """

    # what save_checkpoint records beside the weights: a forecaster of tracks, not a safety model
    output_kind = "trajectory"
    levels = 0
    input_mode = "tracks"

    def __init__(self, hidden: int = 64, embed: int = 32, layers: int = 2, dropout: float = 0.3,
                 heading_frame: bool = False, neighbours: int = 0, neighbour_radius_m: float | None = None,
                 social_rollout: bool = False, neighbour_history: int = 1):
        super().__init__()
        self.spec = {"name": MODEL_NAME, "kwargs": {
            "hidden": int(hidden), "embed": int(embed), "layers": int(layers), "dropout": float(dropout),
            "heading_frame": bool(heading_frame), "neighbours": int(neighbours),
            "neighbour_radius_m": None if neighbour_radius_m is None else float(neighbour_radius_m),
            "social_rollout": bool(social_rollout), "neighbour_history": int(neighbour_history)}}
        self.hidden, self.layers = hidden, layers
        self.heading_frame = bool(heading_frame)
        self.neighbours = int(neighbours)
        self.neighbour_radius_m = None if neighbour_radius_m is None else float(neighbour_radius_m)
        self.social_rollout = bool(social_rollout)
        self.neighbour_history = int(neighbour_history)
        if self.neighbour_history < 1:
            raise SafelandError(f"model.neighbour_history must be at least 1, got {neighbour_history}")
        social = embed if self.neighbours > 0 else 0
        if social:
            self.social = nn.Sequential(nn.Linear(self.neighbour_width, embed), nn.ReLU(), nn.Linear(embed, embed))
        self.enc_in = nn.Linear(4, embed)
        self.encoder = nn.LSTM(embed, hidden, num_layers=layers, dropout=dropout if layers > 1 else 0.0,
                               batch_first=True)
        self.dec_in = nn.Linear(2, embed)
        self.decoder = nn.LSTM(embed + hidden + social, hidden, num_layers=layers,
                               dropout=dropout if layers > 1 else 0.0, batch_first=True)
        self.att_W = nn.Linear(2 * hidden, hidden)  # W in Eq. 5.3, applied to [h_t; e_i]
        self.att_v = nn.Linear(hidden, 1, bias=False)  # v in Eq. 5.3
        self.head = nn.Linear(2 * hidden + social, 2)
        nn.init.zeros_(self.head.weight)  # start as constant velocity
        nn.init.zeros_(self.head.bias)

    @property
    def neighbour_width(self) -> int:
        """Values per neighbour: position (2) and `neighbour_history` displacements (2 each)."""
        return neighbour_width(self.neighbour_history)

    def forward(self, obs_rel: torch.Tensor, pred_len: int, future_rel: torch.Tensor | None = None,
                teacher_forcing: float = 0.0, nbr_rel: torch.Tensor | None = None) -> torch.Tensor:
        """Predict future positions relative to the last observed point.

        Args:
            obs_rel: float32 (B, T_obs, 2) metres, relative to the last observed point.
            pred_len: number of steps to predict.
            future_rel: float32 (B, pred_len, 2) true future (relative), needed for teacher forcing.
            teacher_forcing: probability of feeding the true previous displacement at each step.
            nbr_rel: float32 (B, K, `neighbour_width`) other agents at the last observed step: [x, y] relative
                to the last observed point, then [vx, vy] per step (and the earlier displacements), metres;
                NaN rows = absent. Used when the model has
                `neighbours` > 0 (None = nobody around); ignored otherwise.

        Returns:
            float32 (B, pred_len, 2) predicted positions relative to the last observed point.
        """
        if self.neighbours > 0 and nbr_rel is None:
            nbr_rel = torch.full((obs_rel.shape[0], self.neighbours, self.neighbour_width), float("nan"),
                                 dtype=obs_rel.dtype)
        if self.heading_frame:
            d = obs_rel[:, -1] - obs_rel[:, 0]
            # standing agents (no displacement) keep the data's frame
            heading = torch.where(d.norm(dim=-1) > 1e-6, torch.atan2(d[:, 1], d[:, 0]), torch.zeros_like(d[:, 0]))
            fut = None if future_rel is None else rotate(future_rel, -heading)
            nbr = None if self.neighbours == 0 else rotate_states(nbr_rel, -heading)
            return rotate(self._forward(rotate(obs_rel, -heading), pred_len, fut, teacher_forcing, nbr), heading)
        return self._forward(obs_rel, pred_len, future_rel, teacher_forcing, nbr_rel)

    def social_vector(self, nbr_rel: torch.Tensor) -> torch.Tensor:
        """Max-pooled MLP encoding of the neighbours (B, K, width) -> (B, embed); zeros where nobody is around."""
        nbr_rel = nbr_rel[:, :self.neighbours]
        present = torch.isfinite(nbr_rel[..., 0])
        if self.neighbour_radius_m is not None:
            present = present & (torch.nan_to_num(nbr_rel[..., :2], nan=float("inf")).norm(dim=-1)
                                 <= self.neighbour_radius_m)
        f = self.social(torch.nan_to_num(nbr_rel, nan=0.0))
        f = torch.where(present[..., None], f, torch.full_like(f, float("-inf"))).amax(dim=1)
        return torch.where(present.any(dim=1, keepdim=True), f, torch.zeros_like(f))

    def _forward(self, obs_rel: torch.Tensor, pred_len: int, future_rel: torch.Tensor | None,
                 teacher_forcing: float, nbr_rel: torch.Tensor | None = None) -> torch.Tensor:
        rollout = self.neighbours > 0 and self.social_rollout
        soc = [self.social_vector(nbr_rel)] if self.neighbours > 0 and not rollout else []
        e, (h, c) = self.encoder(torch.relu(self.enc_in(obs_features(obs_rel))))  # Eq. 5.1
        y = obs_rel[:, -1] - obs_rel[:, -2]  # last observed displacement
        true_disp = None
        if future_rel is not None and teacher_forcing > 0:
            prev = torch.cat([torch.zeros_like(future_rel[:, :1]), future_rel], dim=1)
            true_disp = prev[:, 1:] - prev[:, :-1]
        pos = torch.zeros_like(y)
        out = []
        We = self.att_W.weight[:, self.hidden:]  # split W so W e_i is computed once per sequence
        We_e = e @ We.T
        for t in range(pred_len):
            q = h[-1] @ self.att_W.weight[:, :self.hidden].T + self.att_W.bias
            alpha = torch.softmax(self.att_v(torch.tanh(q[:, None, :] + We_e)).squeeze(-1), dim=1)  # Eq. 5.3
            ctx = (alpha[:, :, None] * e).sum(1)
            if rollout:  # neighbours at constant velocity, seen from the agent's predicted state
                ahead = nbr_rel[..., :2] + t * nbr_rel[..., 2:4] - pos[:, None, :]
                rel_v = nbr_rel[..., 2:] - y.repeat(1, self.neighbour_history)[:, None, :]
                soc = [self.social_vector(torch.cat([ahead, rel_v], dim=-1))]
            inp = torch.cat([torch.relu(self.dec_in(y)), ctx, *soc], dim=-1)[:, None, :]
            o, (h, c) = self.decoder(inp, (h, c))  # Eq. 5.2
            y = y + self.head(torch.cat([o[:, 0], ctx, *soc], dim=-1))
            pos = pos + y
            out.append(pos)
            if true_disp is not None:
                use_true = (torch.rand(y.shape[0], 1, device=y.device) < teacher_forcing).to(y.dtype)
                y = use_true * true_disp[:, t] + (1 - use_true) * y
        return torch.stack(out, dim=1)


class Seq2SeqEnsemble(nn.Module):
    """Several `Seq2SeqAttention` members (e.g. different seeds) whose predicted positions are averaged.

    Each member is the thesis model; averaging removes part of the seed-to-seed variance of the deterministic
    forecast (a choice the thesis leaves open). Same forward signature as one member.
    """

    output_kind, levels, input_mode = Seq2SeqAttention.output_kind, 0, Seq2SeqAttention.input_mode

    def __init__(self, members: list[Seq2SeqAttention]):
        super().__init__()
        if not members:
            raise SafelandError("an ensemble needs at least one member model")
        specs = [m.spec["kwargs"] for m in members]
        if any(k != specs[0] for k in specs):
            raise SafelandError("ensemble members must share their network arguments (the model section)")
        self.members = nn.ModuleList(members)
        self.spec = {"name": ENSEMBLE_NAME, "kwargs": {"n_members": len(members), "member": dict(specs[0])}}

    @classmethod
    def build(cls, n_members: int, member: dict) -> "Seq2SeqEnsemble":
        """`n_members` fresh networks of the same arguments (`member`: the model section); what a checkpoint's
        spec rebuilds before its weights are loaded."""
        if int(n_members) < 1:
            raise SafelandError(f"n_members must be at least 1, got {n_members}")
        return cls([build_model(member) for _ in range(int(n_members))])

    @property
    def neighbours(self) -> int:
        return self.members[0].neighbours

    @property
    def neighbour_history(self) -> int:
        return self.members[0].neighbour_history

    def forward(self, obs_rel: torch.Tensor, pred_len: int, future_rel: torch.Tensor | None = None,
                teacher_forcing: float = 0.0, nbr_rel: torch.Tensor | None = None) -> torch.Tensor:
        return torch.stack([m(obs_rel, pred_len, future_rel, teacher_forcing, nbr_rel)
                            for m in self.members]).mean(0)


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


def build_model(cfg: dict) -> Seq2SeqAttention:
    """Network from a {hidden, embed, layers, dropout, heading_frame, neighbours, neighbour_radius_m,
    social_rollout, neighbour_history} dict."""
    c = {**MODEL_DEFAULTS, **cfg}
    radius = c["neighbour_radius_m"]
    return Seq2SeqAttention(hidden=int(c["hidden"]), embed=int(c["embed"]), layers=int(c["layers"]),
                            dropout=float(c["dropout"]), heading_frame=bool(c["heading_frame"]),
                            neighbours=int(c["neighbours"]),
                            neighbour_radius_m=None if radius is None else float(radius),
                            social_rollout=bool(c["social_rollout"]), neighbour_history=int(c["neighbour_history"]))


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
    from safeland.models.checkpoint import model_from_checkpoint, read_checkpoint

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


# Entries of the older forecast format that were neither weights nor the network's arguments; they move to
# `extra` (the training state of a last.pt to `extra.train_state`).
_LEGACY_EXTRA = ("obs_len", "pred_len", "fps", "units", "epoch", "best", "data_counts", "sigma_m",
                 "sigma_m_by_speed", "sigma_speed_edges_m", "sigma_source", "member_paths", "member_epochs",
                 "member_seeds")
_LEGACY_TRAIN_STATE = ("optimizer", "scheduler", "torch_rng", "numpy_rng", "history")


def upgrade_legacy_checkpoint(old: dict, source: str = "checkpoint") -> dict:
    """A checkpoint of the older format "safeland-forecast-seq2seq/1" (already read with weights_only=True) as
    a safeland checkpoint: the same weights, window, sigma and config, nothing recomputed.

    Raises:
        SafelandError: the old file lacks its model section or weights.
    """
    from safeland.models.checkpoint import FORMAT, VERSION

    if not isinstance(old.get("model"), dict) or not ("state_dict" in old or "members" in old):
        raise SafelandError(f"{source}: an old-format forecast checkpoint without its model section or weights")
    net = {**MODEL_DEFAULTS, **{k: old["model"][k] for k in MODEL_KEYS if k in old["model"]}}
    net = build_model(net).spec["kwargs"]  # the arguments as the network records them
    if "members" in old:
        spec = {"name": ENSEMBLE_NAME, "kwargs": {"n_members": len(old["members"]), "member": net}}
        state = {f"members.{i}.{k}": v for i, sd in enumerate(old["members"]) for k, v in sd.items()}
    else:
        spec, state = {"name": MODEL_NAME, "kwargs": net}, dict(old["state_dict"])
    extra = {k: old[k] for k in _LEGACY_EXTRA if k in old}
    if all(k in old for k in _LEGACY_TRAIN_STATE):
        extra["train_state"] = {k: old[k] for k in _LEGACY_TRAIN_STATE}
    config = old.get("config")
    if isinstance(config, dict):
        config = {"task": "forecast", **{("out_dir" if k == "out" else k): v for k, v in config.items()}}
    return {"format": FORMAT, "version": VERSION, "spec": spec, "state_dict": state, "output_kind": "trajectory",
            "levels": 0, "input_mode": "tracks", "normalization": None, "label_scale": None, "config": config,
            "metrics": None, "dtype": "float32", "extra": extra}


def rotate(x: torch.Tensor, angle_rad: torch.Tensor) -> torch.Tensor:
    """Rotate (B, T, 2) points about the origin by per-sample angles (B,)."""
    c, s = torch.cos(angle_rad)[:, None], torch.sin(angle_rad)[:, None]
    return torch.stack([c * x[..., 0] - s * x[..., 1], s * x[..., 0] + c * x[..., 1]], dim=-1)


def rotate_states(x: torch.Tensor, angle_rad: torch.Tensor) -> torch.Tensor:
    """Rotate (B, K, 2m) states [x, y, vx, vy, ...] (every (x, y) pair alike) by per-sample angles (B,)."""
    B, K, W = x.shape
    pairs = x.reshape(B, K * W // 2, 2)
    return rotate(pairs, angle_rad).reshape(B, K, W)


__all__ = ["Seq2SeqAttention", "Seq2SeqEnsemble", "Seq2SeqPredictor", "build_model", "load_predictor",
           "read_forecaster", "forecast_extra", "model_config", "upgrade_legacy_checkpoint", "rotate", "rotate_states",
           "obs_features", "MODEL_NAME", "ENSEMBLE_NAME", "DEFAULT_WEIGHTS", "MODEL_KEYS"]
