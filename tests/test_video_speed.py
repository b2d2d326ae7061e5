"""The speed paths of VideoSafety give the same results as the plain ones: the static model and the previous
frame's share of the ego-motion run in worker threads while the detector runs (`overlap`), the ego-motion's
`PreparedFrame`, and the site selection's kept nadir terms."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.dynamic.detect import Detector
from safeland.dynamic.egomotion import EgoMotion, boxes_to_mask
from safeland.types import SafetyMap
from safeland.dynamic.video import VideoSafety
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
    from safeland.dynamic.egomotion.estimate import _subpixel_offsets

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


class _CountingRunner(BlobRunner):
    """The stand-in detector, counting its calls and those made in VideoSafety's worker threads."""

    calls = in_workers = 0

    def __call__(self, image):
        import threading

        self.calls += 1
        self.in_workers += threading.current_thread().name.startswith("safeland-video")
        return super().__call__(image)


def test_run_detects_the_next_frame_ahead_with_the_same_results_and_keeps_errors_in_order():
    frames = _flight(14)
    for every in (1, 3):
        runs = []
        for ahead in (False, True):
            runner = _CountingRunner()
            vs = VideoSafety(GSD, 5.0, detector=Detector(runner, input_px=640), predictor=_SlowStatic(),
                             forecaster=_cv_forecaster(), landing=LANDING, static_every=4, detect_every=every)
            out = [r for _, r in vs.run(frames)] if ahead else [vs.update(f) for f in frames]
            runs.append((out, runner.calls, runner.in_workers))
        (plain, n_plain, w_plain), (fast, n_fast, w_fast) = runs
        assert n_plain == n_fast  # no detection wasted: only the frames the schedule detects are detected ahead
        assert w_plain == 0 and w_fast == n_fast - 1  # every detection but the first frame's ran ahead
        for a, b in zip(plain, fast):
            assert a.detected == b.detected
            np.testing.assert_array_equal(a.tracks.boxes_xyxy, b.tracks.boxes_xyxy)
            np.testing.assert_array_equal(a.map.ranks, b.map.ranks)
            np.testing.assert_array_equal(a.map.score, b.map.score)
            assert (a.site is None) == (b.site is None) and (a.site is None or a.site.center_px == b.site.center_px)

    def broken():  # the fourth frame cannot be read
        yield from frames[:3]
        raise OSError("frame 4 is unreadable")

    vs = VideoSafety(GSD, 5.0, detector=Detector(BlobRunner(), input_px=640), predictor=None, forecaster="current")
    done = []
    with pytest.raises(OSError, match="frame 4"):
        for _, r in vs.run(broken()):
            done.append(r.index)
    assert done == [0, 1, 2]
