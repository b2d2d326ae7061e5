"""Turn raw model outputs into (score, ranks, confidence) maps.

All three outputs have shape (B, H, W): score float in [0, 1] (1 = safest), ranks int64 in 0..levels-1,
confidence float in [0, 1]. Written with plain tensor ops so it exports to ONNX inside `InferenceWrapper`.

- ordinal (K-1 logits, sub-task k = P(Y >= k)): p_k = sigmoid(logit_k) is made non-increasing in k by a
  running minimum q_k = min(p_1..p_k), which enforces the thesis' consistency rule (a pixel passes rank k only
  if it passed every lower rank). ranks = number of q_k > 0.5 (= the leading run of passed sub-tasks, Eq. 4.5
  shifted to 0-based); score = E[rank] / (K-1) = sum_k q_k / (K-1); confidence = min_k |2 q_k - 1|, the
  certainty of the least certain threshold decision (0 = some sub-task sits at 0.5). `rank_threshold` t
  replaces 0.5 in the rank rule (q_k > t): cost-sensitive decoding. Under the asymmetric cost (alpha 1, beta 3)
  a step up is worth taking only when q_k > beta / (alpha + beta) = 0.75; docs/results.md measures the trade.
- classes (K logits): softmax P; ranks = argmax; score = sum_r r P_r / (K-1); confidence = max_r P_r.
- score (sigmoid score on the Ch. 3 three-grade scale 0 / 0.5 / 1): ranks = 0 where score < 0.25, 2 where
  score < 0.75, else 4 (the grades map to very unsafe / moderately safe / very safe); confidence =
  min(1, distance to the nearest threshold / 0.25).
"""

from __future__ import annotations

import torch
from torch import nn

from safeland.errors import SafelandError


def check_rank_threshold(rank_threshold: float, output_kind: str = "ordinal") -> float:
    """Validate a rank threshold (0.5 = the standard decoding) for a model's output kind."""
    t = float(rank_threshold)
    if not 0.0 < t < 1.0:
        raise SafelandError(f"rank_threshold must be a probability in (0, 1), e.g. 0.75, got {rank_threshold}")
    if t != 0.5 and output_kind != "ordinal":
        raise SafelandError(f"rank_threshold applies to ordinal models (OR-SLZNet); this model's outputs are "
                            f"{output_kind!r}")
    return t


def decode(output_kind: str, outputs: dict[str, torch.Tensor], levels: int = 5, rank_threshold: float = 0.5):
    """Decode model outputs; see the module docstring for the rules.

    Args:
        output_kind: "ordinal", "classes" or "score".
        outputs: the model's forward dict ("logits" (B, K-1|K, H, W) or "score" (B, 1, H, W)).
        levels: number of ranks K.
        rank_threshold: ordinal models: rank >= k where P(Y >= k) exceeds this (0.5 = standard).

    Returns:
        (score float32 (B, H, W) in [0, 1], ranks int64 (B, H, W), confidence float32 (B, H, W) in [0, 1]).
    """
    if output_kind == "ordinal":
        logits = outputs["logits"].float()
        if logits.shape[1] != levels - 1:
            raise SafelandError(f"ordinal outputs need {levels - 1} logits, got {logits.shape[1]}")
        p = torch.sigmoid(logits)
        qs = [p[:, 0]]
        for k in range(1, levels - 1):  # running minimum, unrolled: ONNX has no cummin
            qs.append(torch.minimum(qs[-1], p[:, k]))
        q = torch.stack(qs, dim=1)
        ranks = (q > rank_threshold).long().sum(dim=1)
        score = q.sum(dim=1) / (levels - 1)
        confidence = (2.0 * q - 1.0).abs().amin(dim=1)
        return score, ranks, confidence
    if output_kind == "classes":
        logits = outputs["logits"].float()
        if logits.shape[1] != levels:
            raise SafelandError(f"class outputs need {levels} logits, got {logits.shape[1]}")
        prob = torch.softmax(logits, dim=1)
        r = torch.arange(levels, dtype=prob.dtype, device=prob.device).view(1, -1, 1, 1)
        score = (prob * r).sum(dim=1) / (levels - 1)
        confidence, ranks = prob.max(dim=1)
        return score, ranks.long(), confidence
    if output_kind == "score":
        score = outputs["score"].float()[:, 0].clamp(0.0, 1.0)
        top = levels - 1
        ranks = torch.where(score < 0.25, torch.zeros_like(score),
                            torch.where(score < 0.75, torch.full_like(score, top // 2),
                                        torch.full_like(score, top))).long()
        dist = torch.minimum((score - 0.25).abs(), (score - 0.75).abs())
        confidence = (dist / 0.25).clamp(max=1.0)
        return score, ranks, confidence
    raise SafelandError(f"unknown output kind {output_kind!r}; choose 'ordinal', 'classes' or 'score'")


class InferenceWrapper(nn.Module):
    """Model + decode: forward(image, dfi=None) -> (score, ranks, confidence), each (B, H, W).

    This is what ONNX export and the Predictor run. The wrapped model is put in eval mode. `rank_threshold`
    (ordinal models) is the decoding threshold, baked into an export (see `decode`).
    """

    def __init__(self, model: nn.Module, rank_threshold: float = 0.5) -> None:
        super().__init__()
        self.model = model.eval()
        self.output_kind = model.output_kind
        self.levels = model.levels
        self.input_mode = model.input_mode
        self.rank_threshold = check_rank_threshold(rank_threshold, model.output_kind)
        self.train(False)

    def train(self, mode: bool = True) -> "InferenceWrapper":
        """Always eval: exporters restore the caller's mode afterwards, which must not re-enable BatchNorm updates."""
        return super().train(False)

    def forward(self, image: torch.Tensor | None, dfi: torch.Tensor | None = None):  # noqa: D102
        return decode(self.output_kind, self.model(image, dfi), self.levels, self.rank_threshold)
