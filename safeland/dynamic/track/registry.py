"""Tracker registry: SORT, ByteTrack, OC-SORT and BoT-SORT of the `trackers` package by name."""

from __future__ import annotations

from typing import Any, Callable

from safeland.registry import create_from


def _sort(**kw: Any):
    from trackers import SORTTracker

    return SORTTracker(**kw)


def _bytetrack(**kw: Any):
    from trackers import ByteTrackTracker

    return ByteTrackTracker(**kw)


def _ocsort(**kw: Any):
    from trackers import OCSORTTracker

    return OCSORTTracker(**kw)


def _botsort(**kw: Any):
    from trackers import BoTSORTTracker

    # The homography comes from safeland.dynamic.egomotion; BoT-SORT's own image-based CMC would estimate a second,
    # possibly different, camera motion (and needs the frames), so it is off unless asked for.
    kw.setdefault("enable_cmc", False)
    return BoTSORTTracker(**kw)


# name -> factory(**kwargs) returning a `trackers.core.base.BaseTracker`; kwargs are the trackers
# package's own constructor arguments (e.g. lost_track_buffer, minimum_iou_threshold, frame_rate).
TRACKERS: dict[str, Callable[..., Any]] = {
    "sort": _sort,
    "bytetrack": _bytetrack,
    "ocsort": _ocsort,
    "botsort": _botsort,
}


# The trackers' score thresholds (to start a track; to split detections into the first and second association)
# default to 0.6-0.7, set for YOLOX-like scores. The shipped CenterNet detector returns boxes from 0.3 and its peaks
# seldom pass 0.6 (AeroScapes people: 0.3-0.6), so with those defaults no agent was ever tracked from its
# detections. `detector_thresholds` puts them at the detector's own operating threshold: every box the detector
# returns may start a track, which the tracker confirms only after consecutive matches. (BoT-SORT also weighs its
# association by the score, and with scores below 0.5 it still confirmed no track in tests/test_video.py.)
SCORE_THRESHOLDS = {"sort": ("track_activation_threshold",),
                    "bytetrack": ("track_activation_threshold", "high_conf_det_threshold"),
                    "ocsort": ("high_conf_det_threshold",),
                    "botsort": ("track_activation_threshold", "high_conf_det_threshold")}


def detector_thresholds(name: str, conf: float) -> dict[str, float]:
    """Constructor arguments that set tracker `name`'s score thresholds to a detector's threshold `conf`."""
    return {key: float(conf) for key in SCORE_THRESHOLDS.get(str(name).lower(), ())}


def create_tracker(name: str, **kwargs: Any):
    """Build one of the `trackers` package's trackers by name.

    Args:
        name: a key of `TRACKERS` ("sort", "bytetrack", "ocsort", "botsort").
        **kwargs: constructor arguments of that `trackers` class.

    Returns:
        A `trackers` BaseTracker instance (its `update` takes `supervision.Detections`).

    Raises:
        SafelandError: unknown name or argument.
    """
    return create_from(TRACKERS, str(name).lower(), "tracker (--tracker)", **kwargs)
