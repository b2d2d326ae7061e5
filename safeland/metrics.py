"""Metrics for graded safety maps: confusion matrices, mIoU, accuracy, Dice, MSE/MAE, AMSE, WMSE.

Every rank metric here is a function of the (levels x levels) confusion matrix, so the streaming
`RankAccumulator` only has to add confusion matrices over a dataset and the figures it reports are exactly the
pixel-pooled figures over all images (not means of per-image figures). Pixels whose ground-truth rank equals
`ignore` (255) are excluded from every metric; a predicted 255 (unknown) is counted as rank 0 (very unsafe),
the conservative reading, and never happens with the shipped models.

Conventions:
- mIoU and Dice are macro averages over the ranks *present in the ground truth or the prediction*
  (union > 0); a rank absent from both says nothing about the model and is left out rather than counted as 1.
- AMSE (thesis Eq. 4.3, alpha=1, beta=3): C(Yhat, Y) = alpha*min(0, Yhat-Y)^2 + beta*max(0, Yhat-Y)^2,
  averaged over the pixels of each ground-truth rank; `total` is the pixel-weighted mean over all valid
  pixels. A rank with no ground-truth pixels gets None.
- WMSE (thesis Ch. 5.3.3) on 0..1 scores: mean over valid pixels of w*(pred-true)^2 with w = `over_weight`
  (default 3, the AMSE beta) where pred > true (safety overestimated) and 1 elsewhere.
"""

from __future__ import annotations

import numpy as np

from safeland.errors import SafelandError
from safeland.types import IGNORE, RANK_NAMES

__all__ = [
    "confusion_matrix", "miou", "pixel_accuracy", "dice", "rank_mse", "rank_mae", "amse", "amse_from_confusion",
    "score_mse", "score_mae", "wmse", "rank_metrics_from_confusion", "RankAccumulator",
]


def _check_pair(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    if pred.shape != gt.shape:
        raise SafelandError(f"prediction shape {pred.shape} differs from ground-truth shape {gt.shape}")
    return pred, gt


def confusion_matrix(pred_ranks: np.ndarray, gt_ranks: np.ndarray, levels: int = 5,
                     ignore: int = IGNORE) -> np.ndarray:
    """Confusion matrix of ranks.

    Args:
        pred_ranks: integer array of predicted ranks in 0..levels-1 (any shape); `ignore` is read as rank 0.
        gt_ranks: integer array of the same shape; pixels equal to `ignore` are excluded.
        levels: number of ranks.
        ignore: ground-truth value of excluded pixels.

    Returns:
        int64 (levels, levels) array, rows = ground truth, columns = prediction.
    """
    pred, gt = _check_pair(pred_ranks, gt_ranks)
    gt = gt.astype(np.int64).ravel()
    pred = pred.astype(np.int64).ravel()
    keep = gt != ignore
    gt, pred = gt[keep], pred[keep]
    pred = np.where(pred == ignore, 0, pred)
    if gt.size and (gt.min() < 0 or gt.max() >= levels):
        raise SafelandError(f"ground-truth ranks must be in 0..{levels - 1} or {ignore}, got {gt.min()}..{gt.max()}")
    if pred.size and (pred.min() < 0 or pred.max() >= levels):
        raise SafelandError(f"predicted ranks must be in 0..{levels - 1}, got {pred.min()}..{pred.max()}")
    return np.bincount(gt * levels + pred, minlength=levels * levels).reshape(levels, levels).astype(np.int64)


def _per_class(cm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tp = np.diag(cm).astype(np.float64)
    fp = cm.sum(axis=0) - tp
    fn = cm.sum(axis=1) - tp
    return tp, fp, fn


def _iou_from_confusion(cm: np.ndarray) -> tuple[float, np.ndarray]:
    tp, fp, fn = _per_class(cm)
    union = tp + fp + fn
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.where(union > 0, tp / union, np.nan)
    return (float(np.nanmean(per)) if np.any(union > 0) else float("nan")), per


def _dice_from_confusion(cm: np.ndarray) -> tuple[float, np.ndarray]:
    tp, fp, fn = _per_class(cm)
    denom = 2 * tp + fp + fn
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.where(denom > 0, 2 * tp / denom, np.nan)
    return (float(np.nanmean(per)) if np.any(denom > 0) else float("nan")), per


def amse_from_confusion(cm: np.ndarray, alpha: float = 1.0, beta: float = 3.0) -> dict:
    """AMSE per ground-truth rank and pixel-weighted total from a confusion matrix (rows = GT).

    Returns:
        dict with one key per rank name (`types.RANK_NAMES` for 5 levels, else "rank_<k>") and "total";
        values are floats, or None where that ground-truth rank (or every rank, for total) has no pixels.
    """
    cm = np.asarray(cm, dtype=np.float64)
    levels = cm.shape[0]
    diff = np.arange(levels)[None, :] - np.arange(levels)[:, None]  # Yhat - Y, rows = Y
    cost = alpha * np.minimum(0, diff) ** 2 + beta * np.maximum(0, diff) ** 2
    names = RANK_NAMES if levels == len(RANK_NAMES) else tuple(f"rank_{k}" for k in range(levels))
    out: dict = {}
    for r, name in enumerate(names):
        n = cm[r].sum()
        out[name] = float((cm[r] * cost[r]).sum() / n) if n > 0 else None
    n = cm.sum()
    out["total"] = float((cm * cost).sum() / n) if n > 0 else None
    return out


def rank_metrics_from_confusion(cm: np.ndarray, alpha: float = 1.0, beta: float = 3.0) -> dict:
    """All rank metrics from a confusion matrix (rows = ground truth, columns = prediction).

    Returns:
        dict with miou, acc, dice, mse, mae (floats, NaN when there are no valid pixels), amse (dict, see
        `amse_from_confusion`), iou_per_rank and dice_per_rank (lists, None for absent ranks), n_pixels.
    """
    cm = np.asarray(cm, dtype=np.int64)
    levels = cm.shape[0]
    n = int(cm.sum())
    m_iou, per_iou = _iou_from_confusion(cm)
    m_dice, per_dice = _dice_from_confusion(cm)
    diff = np.arange(levels)[None, :] - np.arange(levels)[:, None]
    if n > 0:
        acc = float(np.trace(cm) / n)
        mse = float((cm * diff ** 2).sum() / n)
        mae = float((cm * np.abs(diff)).sum() / n)
    else:
        acc = mse = mae = float("nan")
    return {
        "miou": m_iou, "acc": acc, "dice": m_dice, "mse": mse, "mae": mae,
        "amse": amse_from_confusion(cm, alpha, beta),
        "iou_per_rank": [None if np.isnan(v) else float(v) for v in per_iou],
        "dice_per_rank": [None if np.isnan(v) else float(v) for v in per_dice],
        "n_pixels": n,
    }


def miou(pred_ranks: np.ndarray, gt_ranks: np.ndarray, levels: int = 5, ignore: int = IGNORE) -> float:
    """Mean IoU over the ranks present in the ground truth or the prediction (see module docstring)."""
    return _iou_from_confusion(confusion_matrix(pred_ranks, gt_ranks, levels, ignore))[0]


def pixel_accuracy(pred_ranks: np.ndarray, gt_ranks: np.ndarray, levels: int = 5, ignore: int = IGNORE) -> float:
    """Fraction of valid pixels whose predicted rank equals the ground truth."""
    cm = confusion_matrix(pred_ranks, gt_ranks, levels, ignore)
    return float(np.trace(cm) / cm.sum()) if cm.sum() else float("nan")


def dice(pred_ranks: np.ndarray, gt_ranks: np.ndarray, levels: int = 5, ignore: int = IGNORE) -> float:
    """Macro Dice (F1) over the ranks present in the ground truth or the prediction."""
    return _dice_from_confusion(confusion_matrix(pred_ranks, gt_ranks, levels, ignore))[0]


def rank_mse(pred_ranks: np.ndarray, gt_ranks: np.ndarray, levels: int = 5, ignore: int = IGNORE) -> float:
    """Mean squared rank difference over valid pixels (ranks as integers 0..levels-1)."""
    return rank_metrics_from_confusion(confusion_matrix(pred_ranks, gt_ranks, levels, ignore))["mse"]


def rank_mae(pred_ranks: np.ndarray, gt_ranks: np.ndarray, levels: int = 5, ignore: int = IGNORE) -> float:
    """Mean absolute rank difference over valid pixels."""
    return rank_metrics_from_confusion(confusion_matrix(pred_ranks, gt_ranks, levels, ignore))["mae"]


def amse(pred_ranks: np.ndarray, gt_ranks: np.ndarray, alpha: float = 1.0, beta: float = 3.0,
         ignore: int = IGNORE, levels: int = 5) -> dict:
    """Asymmetric MSE (thesis Eq. 4.3) per ground-truth rank and in total.

    Args:
        pred_ranks, gt_ranks: integer arrays of the same shape, ranks 0..levels-1; GT `ignore` pixels excluded.
        alpha: weight of underestimated safety (Yhat < Y).
        beta: weight of overestimated safety (Yhat > Y), the dangerous error.

    Returns:
        dict with keys very_unsafe, unsafe, moderately_safe, safe, very_safe, total; None for absent ranks.
    """
    return amse_from_confusion(confusion_matrix(pred_ranks, gt_ranks, levels, ignore), alpha, beta)


def _score_pair(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    pred, gt = _check_pair(pred, gt)
    pred = pred.astype(np.float64)
    gt = gt.astype(np.float64)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != gt.shape:
            raise SafelandError(f"valid mask shape {valid.shape} differs from score shape {gt.shape}")
        pred, gt = pred[valid], gt[valid]
    return pred.ravel(), gt.ravel()


def score_mse(pred_score: np.ndarray, gt_score: np.ndarray, valid: np.ndarray | None = None) -> float:
    """MSE between float score maps in [0, 1] over `valid` pixels (all when None); NaN when none are valid."""
    p, g = _score_pair(pred_score, gt_score, valid)
    return float(np.mean((p - g) ** 2)) if p.size else float("nan")


def score_mae(pred_score: np.ndarray, gt_score: np.ndarray, valid: np.ndarray | None = None) -> float:
    """MAE between float score maps in [0, 1] over `valid` pixels."""
    p, g = _score_pair(pred_score, gt_score, valid)
    return float(np.mean(np.abs(p - g))) if p.size else float("nan")


def wmse(pred_score: np.ndarray, gt_score: np.ndarray, valid: np.ndarray | None = None,
         over_weight: float = 3.0) -> float:
    """Weighted MSE on 0..1 score maps: errors where pred > truth (overestimated safety) weigh `over_weight`.

    WMSE = mean over valid pixels of w * (pred - true)^2, w = over_weight if pred > true else 1. Dividing by the
    pixel count (not by the weight sum) keeps WMSE >= MSE, equal when safety is never overestimated.
    """
    p, g = _score_pair(pred_score, gt_score, valid)
    if not p.size:
        return float("nan")
    w = np.where(p > g, over_weight, 1.0)
    return float(np.mean(w * (p - g) ** 2))


class RankAccumulator:
    """Streams rank predictions over a dataset and reports pooled metrics.

    Example:
        acc = RankAccumulator(levels=5)
        for pred, gt in pairs:
            acc.update(pred, gt)
        print(acc.compute()["miou"])
    """

    def __init__(self, levels: int = 5, ignore: int = IGNORE, alpha: float = 1.0, beta: float = 3.0):
        self.levels = levels
        self.ignore = ignore
        self.alpha = alpha
        self.beta = beta
        self.cm = np.zeros((levels, levels), dtype=np.int64)
        self.n_images = 0
        self._score_sq = 0.0
        self._score_abs = 0.0
        self._score_w = 0.0
        self._score_n = 0

    def update(self, pred_ranks: np.ndarray, gt_ranks: np.ndarray, pred_score: np.ndarray | None = None,
               gt_score: np.ndarray | None = None, valid: np.ndarray | None = None) -> None:
        """Add one image (or a batch: any leading shape) of ranks, optionally with 0..1 scores."""
        self.cm += confusion_matrix(pred_ranks, gt_ranks, self.levels, self.ignore)
        self.n_images += 1 if np.ndim(gt_ranks) <= 2 else int(np.prod(np.shape(gt_ranks)[:-2]))
        if pred_score is not None and gt_score is not None:
            p, g = _score_pair(pred_score, gt_score, valid)
            d = p - g
            self._score_sq += float((d ** 2).sum())
            self._score_abs += float(np.abs(d).sum())
            self._score_w += float((np.where(d > 0, self.beta, 1.0) * d ** 2).sum())
            self._score_n += p.size

    def merge(self, other: "RankAccumulator") -> None:
        """Add another accumulator's counts (e.g. from another process)."""
        self.cm += other.cm
        self.n_images += other.n_images
        self._score_sq += other._score_sq
        self._score_abs += other._score_abs
        self._score_w += other._score_w
        self._score_n += other._score_n

    def compute(self) -> dict:
        """Pooled metrics: n_images, miou, acc, dice, mse, mae, amse{...}, per-rank lists, confusion (list)."""
        out = {"n_images": self.n_images}
        out.update(rank_metrics_from_confusion(self.cm, self.alpha, self.beta))
        if self._score_n:
            out["score_mse"] = self._score_sq / self._score_n
            out["score_mae"] = self._score_abs / self._score_n
            out["score_wmse"] = self._score_w / self._score_n
        out["confusion"] = self.cm.tolist()
        return out

