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

    # The homography comes from safeland.egomotion; BoT-SORT's own image-based CMC would estimate a second,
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
