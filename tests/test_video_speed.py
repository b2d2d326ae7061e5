"""The speed paths of VideoSafety give the same results as the plain ones: the static model and the previous
frame's share of the ego-motion run in worker threads while the detector runs (`overlap`), the ego-motion's
`PreparedFrame`, and the site selection's kept nadir terms."""

from __future__ import annotations

import numpy as np

from safeland.detect import Detector
from safeland.egomotion import EgoMotion, boxes_to_mask
from safeland.types import SafetyMap
from safeland.video import VideoSafety
from test_detect import BlobRunner
from test_video import GSD, LANDING, _cv_forecaster, _flight


class _SlowStatic:
    """A stand-in static model: the ground safe (rank 4), the bright agent unsafe, score 1 - brightness (so the
    map changes with the view)."""

    input_mode, levels, name = "rgb", 5, "stand-in"

    def __init__(self):
        self.calls = 0

    def predict(self, rgb):
        self.calls += 1
        g = rgb.mean(axis=2).astype(np.float32) / 255.0
        ranks = np.where(g < 0.5, 4, 1).astype(np.uint8)
        return SafetyMap(score=1.0 - g, ranks=ranks, confidence=np.ones_like(g), levels=5)


def _run(overlap: bool):
    model = _SlowStatic()
    vs = VideoSafety(GSD, 5.0, detector=Detector(BlobRunner(), input_px=640), predictor=model,
                     forecaster=_cv_forecaster(), landing=LANDING, static_every=4, overlap=overlap)
    return [vs.update(f) for f in _flight(14)], model.calls


def test_overlapped_stages_give_the_same_results():
    (plain, n_plain), (fast, n_fast) = _run(False), _run(True)
    assert n_plain == n_fast == 4  # frames 0, 4, 8, 12: the model runs only when the schedule refreshes
    for a, b in zip(plain, fast):
        np.testing.assert_array_equal(a.motion.H_ref_to_cur, b.motion.H_ref_to_cur)
        np.testing.assert_array_equal(a.map.ranks, b.map.ranks)
        np.testing.assert_array_equal(a.map.score, b.map.score)
        np.testing.assert_array_equal(a.forecasts.mean_px, b.forecasts.mean_px)
        assert a.static_refreshed == b.static_refreshed
        assert (a.site is None) == (b.site is None)
        if a.site is not None:
            assert a.site.center_px == b.site.center_px
    assert sum(r.site is not None for r in fast) >= 5  # there were sites to compare


def test_prepared_frame_gives_the_same_motion():
    frames = _flight(6)
    boxes = np.array([[40.0, 62.0, 60.0, 82.0]])
    mask = boxes_to_mask(boxes, frames[0].shape[:2], pad_px=4)
    plain, ahead = EgoMotion(), EgoMotion()
    for k, f in enumerate(frames):
        ahead.prepare()  # the previous frame's share, done before this frame arrives
        a, b = plain.update(f, mask=mask), ahead.update(f, mask=mask)
        np.testing.assert_array_equal(a.H_prev_to_cur, b.H_prev_to_cur)
        assert a.reliable == b.reliable and (k == 0 or a.reliable)
        if k:
            assert a.info.n_inliers == b.info.n_inliers and a.info.n_inliers >= 12


def test_vectorised_subpixel_fit_matches_the_per_patch_formula():
    from safeland.egomotion.estimate import _subpixel_offsets

    def one(m1, z, p1):  # the per-patch fit it replaced, in the correlation's float32
        den = m1 - 2 * z + p1
        return 0.0 if den >= 0 else float(np.clip(0.5 * (m1 - p1) / den, -0.5, 0.5))

    rng = np.random.default_rng(0)
    nbh = rng.uniform(-1, 1, (500, 5)).astype(np.float32)
    nbh[:, 1] = nbh.max(axis=1) + rng.uniform(0, 0.1, 500).astype(np.float32)  # a peak in the middle
    nbh[:10, 0] = nbh[:10, 1]  # flat sides and a saddle
    nbh[10:20] = 0.5
    got = _subpixel_offsets(nbh)
    want = np.array([(one(a, b, c), one(d, b, e)) for a, b, c, d, e in nbh])
    np.testing.assert_array_equal(got, want)
    assert np.abs(got).max() <= 0.5 and (got[10:20] == 0).all()
