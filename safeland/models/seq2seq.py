"""The thesis' trajectory network: a seq2seq LSTM encoder-decoder with additive attention (Eq. 5.1-5.3).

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

This module is the network alone (what a checkpoint rebuilds); `safeland.dynamic.forecast.seq2seq` wraps it as
a `Forecaster` that takes tracks in data units.
"""

from __future__ import annotations

import torch
from torch import nn

from safeland.errors import SafelandError

# The registered model names (`safeland.models.MODELS`) of a single network and of an ensemble; their
# checkpoints are ordinary safeland checkpoints (safeland.models.checkpoint) with output_kind "trajectory".
MODEL_NAME = "seq2seq-forecast"
ENSEMBLE_NAME = "seq2seq-forecast-ensemble"
# The network arguments (the `model` section of configs and checkpoints) and their defaults: the thesis'
# single-track model. Checkpoints written before a key existed were trained with its default.
MODEL_DEFAULTS = {"hidden": 64, "embed": 32, "layers": 2, "dropout": 0.3, "heading_frame": False, "neighbours": 0,
                  "neighbour_radius_m": None, "social_rollout": False, "neighbour_history": 1}
MODEL_KEYS = tuple(MODEL_DEFAULTS)


def neighbour_width(history: int = 1) -> int:
    """Values per neighbour state: position (2) and `history` displacements (2 each)."""
    return 2 + 2 * int(history)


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


def rotate(x: torch.Tensor, angle_rad: torch.Tensor) -> torch.Tensor:
    """Rotate (B, T, 2) points about the origin by per-sample angles (B,)."""
    c, s = torch.cos(angle_rad)[:, None], torch.sin(angle_rad)[:, None]
    return torch.stack([c * x[..., 0] - s * x[..., 1], s * x[..., 0] + c * x[..., 1]], dim=-1)


def rotate_states(x: torch.Tensor, angle_rad: torch.Tensor) -> torch.Tensor:
    """Rotate (B, K, 2m) states [x, y, vx, vy, ...] (every (x, y) pair alike) by per-sample angles (B,)."""
    B, K, W = x.shape
    pairs = x.reshape(B, K * W // 2, 2)
    return rotate(pairs, angle_rad).reshape(B, K, W)
