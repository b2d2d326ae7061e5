"""Contract of `safeland/dynamic/track/trackers_adapter.py` with the `trackers` package.

The adapter uses names `trackers` does not promise to keep (a private predict step, tracklet internals).
Each test here checks one of them on the installed `trackers`, so that an upgrade that moves any of them fails
here, by name, instead of silently tracking without camera-motion compensation.
"""

from __future__ import annotations

import inspect
import tomllib
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
from packaging.requirements import Requirement

from safeland.dynamic.track import TRACKERS, MultiObjectTracker, create_tracker
from safeland.dynamic.track import trackers_adapter as adapter

ROOT = Path(__file__).resolve().parents[1]


def _dependency() -> Requirement:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    return next(Requirement(d) for d in deps if Requirement(d).name == "trackers")


def test_version_bound_in_pyproject_is_the_adapters_and_holds():
    dep = _dependency()
    assert str(dep.specifier) and str(dep) == str(Requirement(adapter.SUPPORTED)), (
        f"pyproject.toml pins {dep}, the adapter was checked against {adapter.SUPPORTED}; keep them equal")
    assert any(s.operator in ("<", "<=", "==", "~=") for s in dep.specifier), "the trackers pin needs an upper bound"
    installed = version("trackers")
    assert dep.specifier.contains(installed), f"installed trackers {installed} is outside {dep.specifier}"


def test_predict_step_exists_with_the_signature_the_hook_wraps():
    from trackers.core.base import BaseTracker

    params = list(inspect.signature(BaseTracker._predict_tracklets).parameters)
    assert params == ["self", "tracklets", "timing"], f"BaseTracker._predict_tracklets is now {params}"


def _frame(k: int) -> np.ndarray:
    return np.array([[100.0 + 3 * k, 50, 140 + 3 * k, 130], [300.0, 200 - 2 * k, 340, 280 - 2 * k]])


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_every_update_calls_the_hook_before_association_with_kalman_tracklets(name):
    """update() calls the wrapped predict once per frame with the live tracklets, whose state layout the
    adapter knows (else CMC would silently do nothing)."""
    tracker = create_tracker(name, minimum_consecutive_frames=1)
    seen: list[list] = []
    adapter.hook_predict(tracker, lambda tracklets: seen.append(list(tracklets)))
    import supervision as sv

    for k in range(4):
        tracker.update(sv.Detections(xyxy=_frame(k).astype(np.float32), confidence=np.full(2, 0.9, np.float32),
                                     class_id=np.zeros(2, int)))
    assert len(seen) == 4, f"{name}: the predict step ran {len(seen)} times in 4 updates"
    live = adapter.tracklets(tracker)
    assert len(live) == 2 and seen[-1] and all(t in live for t in seen[-1])
    for trk in live:
        assert adapter.state_kind(trk) is not None, f"{name}: unknown state estimator {type(trk.state_estimator)}"
        x, p = adapter.kalman_state(trk)
        assert p.shape == (np.size(x), np.size(x))
        assert adapter.state_box(trk).shape == (4,) and adapter.tracklet_id(trk) >= 0
        assert isinstance(adapter.never_matched(trk), bool) and not adapter.never_matched(trk)
        x2 = np.asarray(x, dtype=np.float64).copy()
        x2.reshape(-1)[0] += 5.0
        adapter.set_kalman_state(trk, x2.reshape(np.shape(x)), p)
        assert np.allclose(adapter.kalman_state(trk)[0], x2), f"{name}: the Kalman state cannot be replaced"


def test_ocsort_history_fields():
    tracker = create_tracker("ocsort", minimum_consecutive_frames=1)
    import supervision as sv

    for k in range(3):
        tracker.update(sv.Detections(xyxy=_frame(k).astype(np.float32), confidence=np.full(2, 0.9, np.float32)))
    trk = adapter.tracklets(tracker)[0]
    for attr in adapter.OCSORT_BOX_HISTORY + ("observations", "velocity", "_frozen_state"):
        assert hasattr(trk, attr), f"OC-SORT tracklets no longer have {attr!r}"
    assert isinstance(trk.observations, dict) and np.shape(trk.velocity) == (2,)
    calls = []
    adapter.map_ocsort_history(trk, lambda x, p: (x, p), lambda b: calls.append("box") or b,
                               lambda d, box: calls.append("dir") or d)
    assert calls.count("box") >= 2 and calls.count("dir") == 1


@pytest.mark.parametrize("name", sorted(TRACKERS))
def test_idle_frames_skipped_equal_idle_frames_run(name):
    """`count_idle_frames` stands for empty updates on an empty tracker (BoT-SORT counts frames)."""
    out = []
    for skip in (False, True):
        mot = MultiObjectTracker(name, minimum_consecutive_frames=1)
        if skip:
            mot.skip_idle_frames(5)
        else:
            for _ in range(5):
                mot.update(np.zeros((0, 4)))
        ids = [mot.update(_frame(k), np.full(2, 0.9)).ids.tolist() for k in range(4)]
        out.append(ids)
    assert out[0] == out[1], f"{name}: skipping idle frames changed the tracks"


def test_botsort_frame_counter_and_cmc_switch():
    from trackers import BoTSORTTracker

    assert "enable_cmc" in inspect.signature(BoTSORTTracker).parameters
    assert hasattr(create_tracker("botsort"), "frame_id"), "BoT-SORT no longer counts frames in frame_id"


@pytest.mark.parametrize("name,args", [
    ("sort", ("lost_track_buffer", "minimum_iou_threshold", "minimum_consecutive_frames", "frame_rate")),
    ("bytetrack", ("lost_track_buffer", "minimum_iou_threshold", "minimum_consecutive_frames", "frame_rate")),
    ("ocsort", ("lost_track_buffer", "minimum_iou_threshold", "minimum_consecutive_frames", "frame_rate")),
    ("botsort", ("lost_track_buffer", "minimum_iou_threshold_first_assoc", "minimum_consecutive_frames",
                 "frame_rate")),
])
def test_constructor_arguments_safeland_track_passes(name, args):
    """`safeland track` passes these (--lost-track-buffer, --iou, --min-hits, --frame-rate)."""
    cls = type(create_tracker(name))
    params = inspect.signature(cls).parameters
    missing = [a for a in args if a not in params]
    assert not missing, f"{cls.__name__} no longer takes {missing}"


def test_eval_functions():
    from trackers.eval import box_iou, compute_clear_metrics, compute_hota_metrics, compute_identity_metrics

    assert "box_format" in inspect.signature(box_iou).parameters
    for fn in (compute_clear_metrics, compute_identity_metrics):
        assert "threshold" in inspect.signature(fn).parameters, fn.__name__
    inspect.signature(compute_hota_metrics).bind([], [], [])
    iou = adapter.box_iou(np.array([[0, 0, 10, 10.0]]), np.array([[5, 0, 10, 10.0]]), "xywh")
    assert iou.shape == (1, 1) and abs(iou[0, 0] - 50 / 150) < 1e-9
