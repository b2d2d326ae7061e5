"""Training losses for the three output kinds.

Every loss is an nn.Module called as `loss_fn(outputs, batch) -> (loss, logs)`: `outputs` is the model's dict,
`batch` has "ranks" int64 (B, H, W) with 255 = ignored (ordinal, classes) or "scores" float (B, H, W) in [0, 1]
plus "valid" bool (B, H, W) (score). `logs` maps names to Python floats. Ignored pixels contribute nothing.

Ordinal loss (thesis Eq. 4.6-4.8 with Eq. 4.3):
    L = sum_k [ Dice_k + w_k * wBCE_k ] + rank_loss_weight * L_g
- sub-task targets y_k = 1(Y >= k), k = 1..K-1 (Eq. 4.4), p_k = sigmoid(logit_k);
- Dice_k = 1 - (2 sum p_k y_k + 1) / (sum p_k + sum y_k + 1) over the valid pixels of the batch (soft Dice,
  +1 smoothing so a sub-task with no positives and no predictions costs 0);
- wBCE_k = mean over valid pixels of -(w1_k y_k log p_k + w0_k (1 - y_k) log(1 - p_k)) (Eq. 4.8), with the
  per-class weights `pos_weights` = w1 and `neg_weights` = w0 (default 1);
- w_k = `weights[k]`, one number per sub-task. The thesis lists exactly such a 4-vector per dataset
  ("asymmetric loss weights", Figs. 4.6-4.10) without saying which term it multiplies; here it scales that
  sub-task's BCE, so [25, 5, 5, 5] (AeroScapes) makes the very-unsafe-vs-rest decision 5x as important as
  the others. Presets: aeroscapes [25,5,5,5], icg [50,5,5,5], midair/valid [10,25,5,10], uavid [25,10,10,10];
  no preset and no weights = all ones (the thesis' symmetric "DBCE").
- L_g = mean over valid pixels of C(R, Y) = alpha * min(0, R - Y)^2 + beta * max(0, R - Y)^2 (Eq. 4.3) on the
  differentiable rank R = sum_k h(p_k), h(p) = 1 / (1 + exp(a (delta - p))), a = 100, delta = 0.5 (Sec. 4.2.5).
  beta > alpha makes over-estimating safety (R > Y) cost beta/alpha times more than under-estimating.
- `rank_weights` (K numbers, default all 1): class rebalancing by ground-truth rank. Pixel i of rank Y_i
  weighs rank_weights[Y_i] in the wBCE and L_g means, which become weighted means (sum w_i l_i / sum w_i),
  so the loss keeps its scale and a rare rank (e.g. very unsafe at 2-5 % of the pixels) can count as much
  as a common one. Dice, already insensitive to class frequency, is unchanged.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from safeland.errors import SafelandError
from safeland.registry import create_from

IGNORE = 255

# Thesis per-sub-task weights (Figs. 4.6-4.10, Table 4.4).
WEIGHT_PRESETS = {
    "aeroscapes": (25.0, 5.0, 5.0, 5.0),
    "icg": (50.0, 5.0, 5.0, 5.0),
    "midair": (10.0, 25.0, 5.0, 10.0),
    "valid": (10.0, 25.0, 5.0, 10.0),
    "uavid": (25.0, 10.0, 10.0, 10.0),
}


def _vector(name: str, value, n: int) -> torch.Tensor:
    if value is None:
        return torch.ones(n)
    t = torch.as_tensor(value, dtype=torch.float32).flatten()
    if t.numel() == 1:
        t = t.repeat(n)
    if t.numel() != n or not torch.isfinite(t).all() or (t < 0).any():
        raise SafelandError(f"loss argument {name} must be {n} non-negative numbers (one per sub-task), got {value}")
    return t


def _ranks(batch: dict, like: torch.Tensor) -> torch.Tensor:
    if "ranks" not in batch:
        raise SafelandError("this loss needs batch['ranks'] (int64 (B, H, W), 255 = ignored)")
    ranks = batch["ranks"].to(like.device).long()
    if ranks.shape != (like.shape[0],) + tuple(like.shape[2:]):
        raise SafelandError(f"batch['ranks'] shape {tuple(ranks.shape)} does not match the output "
                            f"{(like.shape[0],) + tuple(like.shape[2:])}")
    return ranks


class OrdinalLoss(nn.Module):
    """Dice + weighted BCE per sub-task + asymmetric global rank loss; see the module docstring."""

    def __init__(self, weights=None, preset: str | None = None, alpha: float = 1.0, beta: float = 1.0,
                 rank_loss_weight: float = 1.0, a: float = 100.0, delta: float = 0.5,
                 pos_weights=None, neg_weights=None, dice_weight: float = 1.0, levels: int = 5,
                 rank_weights=None) -> None:
        super().__init__()
        n = levels - 1
        if preset is not None:
            if preset not in WEIGHT_PRESETS:
                raise SafelandError(f"unknown loss preset {preset!r}; choose one of {sorted(WEIGHT_PRESETS)}")
            if weights is not None:
                raise SafelandError("give either loss weights or preset, not both")
            weights = WEIGHT_PRESETS[preset]
        if alpha < 0 or beta < 0:
            raise SafelandError(f"alpha and beta must be non-negative, got alpha={alpha}, beta={beta}")
        self.register_buffer("weights", _vector("weights", weights, n))
        self.register_buffer("pos_weights", _vector("pos_weights", pos_weights, n))
        self.register_buffer("neg_weights", _vector("neg_weights", neg_weights, n))
        rw = _vector("rank_weights", rank_weights, levels)
        if rank_weights is not None and not (rw > 0).any():
            raise SafelandError("loss argument rank_weights needs at least one positive weight")
        self.register_buffer("rank_weights", rw)
        self.alpha, self.beta = float(alpha), float(beta)
        self.rank_loss_weight, self.dice_weight = float(rank_loss_weight), float(dice_weight)
        self.a, self.delta = float(a), float(delta)
        self.levels = levels

    def forward(self, outputs: dict, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:  # noqa: D102
        logits = outputs["logits"]
        n = self.levels - 1
        if logits.dim() != 4 or logits.shape[1] != n:
            raise SafelandError(f"ordinal loss expects logits (B, {n}, H, W), got {tuple(logits.shape)}")
        ranks = _ranks(batch, logits)
        valid = ranks != IGNORE
        if ((ranks < 0) | ((ranks >= self.levels) & valid)).any():
            raise SafelandError(f"batch['ranks'] must hold 0..{self.levels - 1} or 255 (ignored)")
        # (N, K-1) over valid pixels only, so ignored pixels cannot contribute to any term.
        lg = logits.permute(0, 2, 3, 1)[valid].float()
        y_rank = ranks[valid]
        if y_rank.numel() == 0:
            zero = logits.sum() * 0.0  # keeps the graph so backward works on all-ignored crops
            return zero, {"loss": 0.0, "dice": 0.0, "bce": 0.0, "rank": 0.0}
        ks = torch.arange(1, n + 1, device=logits.device)
        y = (y_rank[:, None] >= ks[None, :]).float()
        p = torch.sigmoid(lg)
        dice = 1.0 - (2.0 * (p * y).sum(0) + 1.0) / (p.sum(0) + y.sum(0) + 1.0)  # (K-1,)
        # log-sigmoid form of Eq. 4.8: stable for large |logit|.
        w = self.rank_weights[y_rank]  # (N,) class rebalancing by GT rank (all ones by default)
        w = w / w.sum().clamp_min(1e-12)
        bce = -(w[:, None] * (self.pos_weights * y * F.logsigmoid(lg)
                              + self.neg_weights * (1 - y) * F.logsigmoid(-lg))).sum(0)
        h = torch.sigmoid(self.a * (p - self.delta))  # = 1 / (1 + exp(a (delta - p)))
        diff = h.sum(1) - y_rank.float()
        cost = self.alpha * torch.clamp(diff, max=0) ** 2 + self.beta * torch.clamp(diff, min=0) ** 2
        rank = (w * cost).sum()
        dice_sum = dice.sum()
        bce_sum = (self.weights * bce).sum()
        loss = self.dice_weight * dice_sum + bce_sum + self.rank_loss_weight * rank
        logs = {"loss": float(loss.detach()), "dice": float(dice_sum.detach()), "bce": float(bce_sum.detach()),
                "rank": float(rank.detach())}
        return loss, logs


class ClassesLoss(nn.Module):
    """Cross-entropy over the 5 rank classes (SEG-SLZNet), ignore index 255; optional per-class weights."""

    def __init__(self, class_weights=None, levels: int = 5) -> None:
        super().__init__()
        w = None if class_weights is None else _vector("class_weights", class_weights, levels)
        self.register_buffer("class_weights", w)
        self.levels = levels

    def forward(self, outputs: dict, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:  # noqa: D102
        logits = outputs["logits"]
        ranks = _ranks(batch, logits)
        if not (ranks != IGNORE).any():
            zero = logits.sum() * 0.0
            return zero, {"loss": 0.0, "ce": 0.0}
        loss = F.cross_entropy(logits.float(), ranks, weight=self.class_weights, ignore_index=IGNORE)
        return loss, {"loss": float(loss.detach()), "ce": float(loss.detach())}


class ScoreLoss(nn.Module):
    """MAE (`kind="mae"`) or MSE (`kind="mse"`) between the predicted and target scores on valid pixels (Ch. 3)."""

    def __init__(self, kind: str = "mae") -> None:
        super().__init__()
        if kind not in ("mae", "mse"):
            raise SafelandError(f"score loss kind must be 'mae' or 'mse', got {kind!r}")
        self.kind = kind

    def forward(self, outputs: dict, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:  # noqa: D102
        score = outputs["score"][:, 0].float()
        if "scores" not in batch:
            raise SafelandError("the score loss needs batch['scores'] (float (B, H, W) in [0, 1]) and batch['valid']")
        target = batch["scores"].to(score.device).float()
        valid = batch.get("valid")
        valid = torch.ones_like(target, dtype=torch.bool) if valid is None else valid.to(score.device).bool()
        if target.shape != score.shape or valid.shape != score.shape:
            raise SafelandError(f"batch['scores']/['valid'] shape {tuple(target.shape)} does not match the "
                                f"output {tuple(score.shape)}")
        if not valid.any():
            zero = score.sum() * 0.0
            return zero, {"loss": 0.0, self.kind: 0.0}
        err = (score - target)[valid]
        loss = err.abs().mean() if self.kind == "mae" else (err ** 2).mean()
        return loss, {"loss": float(loss.detach()), self.kind: float(loss.detach())}


def create_loss(output_kind: str, **kwargs) -> nn.Module:
    """Build the loss for a model's `output_kind`: "ordinal", "classes", "score" or "detections".

    Keyword arguments go to `OrdinalLoss`, `ClassesLoss` or `ScoreLoss` (e.g. `preset="aeroscapes"`,
    `alpha=1, beta=3`; `kind="mse"`).
    """
    from safeland.models.centernet import CenterNetLoss

    table = {"ordinal": OrdinalLoss, "classes": ClassesLoss, "score": ScoreLoss, "detections": CenterNetLoss}
    return create_from(table, output_kind, "loss for output kind", **kwargs)
