"""Metrics on hand-computed cases."""

import math

import numpy as np
import pytest

from safeland import metrics
from safeland.errors import SafelandError

# 2x3 case: GT ranks and a prediction with one overestimate (+2), one underestimate (-1), one ignored pixel.
GT = np.array([[0, 0, 4], [2, 255, 3]])
PRED = np.array([[0, 2, 4], [1, 4, 3]])


def test_confusion_matrix_excludes_ignored_pixels():
    cm = metrics.confusion_matrix(PRED, GT)
    expected = np.zeros((5, 5), dtype=np.int64)
    expected[0, 0] = 1
    expected[0, 2] = 1
    expected[4, 4] = 1
    expected[2, 1] = 1
    expected[3, 3] = 1
    np.testing.assert_array_equal(cm, expected)
    assert cm.sum() == 5


def test_amse_by_hand():
    out = metrics.amse(PRED, GT)
    assert set(out) == {"very_unsafe", "unsafe", "moderately_safe", "safe", "very_safe", "total"}
    # very unsafe: pixels (0 -> 0) cost 0, (0 -> 2) overestimate by 2 costs beta*4 = 12; mean 6.
    assert out["very_unsafe"] == pytest.approx(6.0)
    assert out["unsafe"] is None  # no GT pixel of rank 1
    # moderately safe: 2 -> 1 underestimate costs alpha*1 = 1.
    assert out["moderately_safe"] == pytest.approx(1.0)
    assert out["safe"] == pytest.approx(0.0)
    assert out["very_safe"] == pytest.approx(0.0)
    # total: (0 + 12 + 0 + 1 + 0) / 5 valid pixels.
    assert out["total"] == pytest.approx(13 / 5)


def test_amse_symmetric_and_custom_weights():
    out = metrics.amse(PRED, GT, alpha=2.0, beta=1.0)
    assert out["very_unsafe"] == pytest.approx(2.0)  # 1 * 4 / 2
    assert out["moderately_safe"] == pytest.approx(2.0)
    assert out["total"] == pytest.approx((4 + 2) / 5)


def test_miou_acc_dice_mse_by_hand():
    # Ranks present in GT or pred: 0, 1, 2, 3, 4 (1 only predicted).
    # IoU: r0 1/2, r1 0/1, r2 0/2, r3 1, r4 1 -> mean 2.5/5.
    assert metrics.miou(PRED, GT) == pytest.approx(0.5)
    assert metrics.pixel_accuracy(PRED, GT) == pytest.approx(3 / 5)
    # Dice: r0 2/3, r1 0, r2 0, r3 1, r4 1.
    assert metrics.dice(PRED, GT) == pytest.approx((2 / 3 + 2) / 5)
    assert metrics.rank_mse(PRED, GT) == pytest.approx((4 + 1) / 5)
    assert metrics.rank_mae(PRED, GT) == pytest.approx((2 + 1) / 5)


def test_miou_leaves_out_ranks_absent_from_both():
    gt = np.array([[0, 0, 4, 4]])
    assert metrics.miou(gt, gt) == 1.0
    pred = np.array([[0, 4, 4, 4]])
    # r0: 1/2, r4: 2/3.
    assert metrics.miou(pred, gt) == pytest.approx((0.5 + 2 / 3) / 2)


def test_all_ignored_gives_nan_and_none():
    gt = np.full((3, 3), 255)
    r = metrics.rank_metrics_from_confusion(metrics.confusion_matrix(np.zeros((3, 3)), gt))
    assert math.isnan(r["miou"]) and math.isnan(r["acc"])
    assert r["amse"]["total"] is None and r["amse"]["very_unsafe"] is None


def test_bad_inputs():
    with pytest.raises(SafelandError):
        metrics.confusion_matrix(np.zeros((2, 2)), np.zeros((3, 3)))
    with pytest.raises(SafelandError):
        metrics.confusion_matrix(np.zeros((2, 2)), np.full((2, 2), 7))


def test_score_metrics_and_wmse():
    gt = np.array([0.0, 0.5, 1.0, 1.0])
    pred = np.array([0.5, 0.5, 0.5, 1.0])
    valid = np.array([True, True, True, False])
    assert metrics.score_mse(pred, gt, valid) == pytest.approx((0.25 + 0 + 0.25) / 3)
    assert metrics.score_mae(pred, gt, valid) == pytest.approx(1.0 / 3)
    # Overestimate at pixel 0 weighs 3, underestimate at pixel 2 weighs 1.
    assert metrics.wmse(pred, gt, valid) == pytest.approx((3 * 0.25 + 0.25) / 3)
    assert metrics.wmse(pred, gt, valid, over_weight=1.0) == pytest.approx(metrics.score_mse(pred, gt, valid))


def test_accumulator_pools_pixels_across_images():
    acc = metrics.RankAccumulator()
    acc.update(PRED[:1], GT[:1], pred_score=PRED[:1] / 4, gt_score=GT[:1] / 4)
    acc.update(PRED[1:], GT[1:])
    out = acc.compute()
    assert out["n_images"] == 2
    assert out["amse"]["total"] == pytest.approx(13 / 5)
    assert out["miou"] == pytest.approx(0.5)
    assert out["confusion"][0][2] == 1
    # Scores of the first row only: errors 0, 0.5 (over), 0.
    assert out["score_mse"] == pytest.approx(0.25 / 3)
    assert out["score_wmse"] == pytest.approx(0.75 / 3)
    other = metrics.RankAccumulator()
    other.update(PRED, GT)
    acc.merge(other)
    assert acc.compute()["n_pixels"] == 10
