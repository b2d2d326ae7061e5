"""The one place that knows the internals of the `trackers` package that safeland relies on.

safeland's camera-motion compensation (`safeland.dynamic.track.cmc`) must act between a tracker's Kalman predict and
its association step, and must move the tracklets' states. The `trackers` package has no public hook for
that, so this module uses what `trackers` 2.6 has:

- `BaseTracker._predict_tracklets(tracklets, timing)`, called by every tracker's `update()` before
  association: `hook_predict` wraps it on one tracker instance (the class is left alone);
- the tracklets' `state_estimator` (one of the XYXY / XCYCWH / XCYCSR estimators of
  `trackers.utils.state_representations`) and its `kf.state` / `kf.state_covariance`;
- `age`, `time_since_update`, `tracker_id` and `get_state_bbox()` of every tracklet;
- BoT-SORT's frame counter `frame_id` (its first frame starts tracks at once), which `count_idle_frames`
  advances for frames skipped because nothing was there to track;
- OC-SORT's observation history: `_frozen_state`, `last_observation`, `previous_to_last_observation`,
  `observations` and `velocity` (a unit direction stored as (dy, dx)).

Nothing else in safeland touches these names. `SUPPORTED` is the version range these were checked against;
it is also the bound in pyproject.toml, and `tests/test_trackers_contract.py` fails loudly, naming what
changed, when an installed `trackers` no longer has them.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from safeland.errors import SafelandError

SUPPORTED = "trackers>=2.6,<2.7"  # keep equal to the dependency in pyproject.toml (a test checks)

# the tracklet attributes OC-SORT keeps of its past observations (previous-frame pixels)
OCSORT_BOX_HISTORY = ("last_observation", "previous_to_last_observation")


def hook_predict(tracker: Any, after_predict: Callable[[list[Any]], None]) -> None:
    """Make `tracker.update()` call `after_predict(tracklets)` right after its Kalman predict.

    Only this tracker instance is affected: an instance attribute shadows the class method.

    Raises:
        SafelandError: the installed `trackers` has no such step (an unsupported version).
    """
    original = getattr(tracker, "_predict_tracklets", None)
    if original is None:
        raise SafelandError(f"the installed 'trackers' package has no _predict_tracklets step to compensate camera "
                            f"motion in; install {SUPPORTED}")

    def predict_then(tracklets: list[Any], timing: Any) -> None:
        original(tracklets, timing)
        after_predict(tracklets)

    tracker._predict_tracklets = predict_then


def tracklets(tracker: Any) -> list[Any]:
    """The tracker's live tracklets."""
    return tracker.tracks


def count_idle_frames(tracker: Any, n: int) -> None:
    """Do to `tracker`, which holds no tracklet, what `n` updates without detections would do, in O(1).

    Every `trackers` tracker returns at once from such an update; only BoT-SORT counts it (`frame_id`).
    """
    if len(tracker.tracks):
        raise SafelandError("count_idle_frames: the tracker still holds tracklets; run its updates instead")
    if hasattr(tracker, "frame_id"):
        tracker.frame_id += int(n)


def tracklet_id(trk: Any) -> int:
    """The tracklet's id as `trackers` counts it (from 0; -1 while not confirmed)."""
    return int(trk.tracker_id)


def state_box(trk: Any) -> np.ndarray:
    """The tracklet's Kalman state as an xyxy box, float64 (4,)."""
    return np.asarray(trk.get_state_bbox(), dtype=np.float64)


def never_matched(trk: Any) -> bool:
    """Never matched since it was started (every predict since then missed): it has no velocity yet."""
    return trk.age == trk.time_since_update


def state_kind(trk: Any) -> str | None:
    """"xyxy", "xcycwh" or "xcycsr": the layout of the tracklet's Kalman state, or None (no Kalman state)."""
    from trackers.utils.state_representations import (
        XCYCSRStateEstimator,
        XCYCWHStateEstimator,
        XYXYStateEstimator,
    )

    est = getattr(trk, "state_estimator", None)
    if isinstance(est, XYXYStateEstimator):
        return "xyxy"
    if isinstance(est, XCYCWHStateEstimator):
        return "xcycwh"
    if isinstance(est, XCYCSRStateEstimator):
        return "xcycsr"
    return None


def kalman_state(trk: Any) -> tuple[np.ndarray, np.ndarray]:
    """(state, covariance) of the tracklet's Kalman filter (the arrays themselves, not copies)."""
    kf = trk.state_estimator.kf
    return kf.state, kf.state_covariance


def set_kalman_state(trk: Any, state: np.ndarray, covariance: np.ndarray | None = None) -> None:
    """Replace the tracklet's Kalman state (and covariance, unless None)."""
    kf = trk.state_estimator.kf
    kf.state = state
    if covariance is not None:
        kf.state_covariance = covariance


def map_ocsort_history(trk: Any, map_state: Callable, map_box: Callable, map_direction: Callable) -> None:
    """Map OC-SORT's stored observations of a tracklet (no-op for the other trackers' tracklets).

    Args:
        trk: a tracklet.
        map_state: (state, covariance or None) -> (state, covariance), for the frozen (ORU) state.
        map_box: xyxy box -> xyxy box, for every stored observation.
        map_direction: (unit direction (dx, dy), xyxy state box) -> new unit (dx, dy), or None to keep it.
    """
    frozen = getattr(trk, "_frozen_state", None)
    if isinstance(frozen, dict) and "state" in frozen:
        frozen["state"], frozen["state_covariance"] = map_state(frozen["state"], frozen.get("state_covariance"))
    for attr in OCSORT_BOX_HISTORY:
        val = getattr(trk, attr, None)
        if val is not None:
            setattr(trk, attr, map_box(val))
    obs = getattr(trk, "observations", None)
    if isinstance(obs, dict):
        for k in list(obs):
            obs[k] = map_box(obs[k])
    vel = getattr(trk, "velocity", None)
    if vel is not None and hasattr(trk, "observations"):
        d = map_direction(np.array([vel[1], vel[0]], dtype=np.float64), state_box(trk))  # stored as (dy, dx)
        if d is not None:
            trk.velocity = np.array([d[1], d[0]])


def box_iou(a: np.ndarray, b: np.ndarray, box_format: str = "xyxy") -> np.ndarray:
    """Pairwise IoU (len(a), len(b)) of two box sets, by `trackers.eval.box_iou`."""
    from trackers.eval import box_iou as _iou

    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    return np.asarray(_iou(a, b, box_format=box_format), dtype=np.float64)
