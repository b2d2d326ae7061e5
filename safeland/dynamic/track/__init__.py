"""Multi-object tracking on top of the Apache-2.0 `trackers` package.

Modules:

- `registry`: `TRACKERS` / `create_tracker(name, **kwargs)`: SORT, ByteTrack, OC-SORT and BoT-SORT.
- `tracker`: `MultiObjectTracker.update(boxes_xyxy, scores, class_ids, homography=None) -> Tracks`: one frame
  in, confirmed tracks out, with camera-motion compensation (CMC) from a homography computed elsewhere
  (`safeland.dynamic.egomotion`); `run_tracker_on_mot` for a whole detection file.
- `cmc`: mapping tracklet states (means, covariances, OC-SORT's history) through a homography.
- `mot`: MOTChallenge I/O, `read_mot` / `write_mot` (`frame,id,left,top,width,height,conf,x,y,z`).
- `evaluate`: `evaluate_mot(gt, res)`: HOTA, CLEAR (MOTA...) and Identity (IDF1...) with `trackers.eval`.
- `trackers_adapter`: the only module that touches the `trackers` package's internals (the predict step and
  the tracklets' states); its version bound and `tests/test_trackers_contract.py` guard them.

Coordinates are pixels of the current frame, boxes are xyxy (x1, y1, x2, y2) unless a name says xywh
(MOT files store left, top, width, height).

May import: the base modules and the earlier stages (`egomotion`, `detect`).
"""

from safeland.dynamic.track.cmc import follow_unproven_tracklets, homography_jacobian, warp_box_xyxy, warp_tracklets
from safeland.dynamic.track.evaluate import evaluate_mot, evaluate_mot_files
from safeland.dynamic.track.mot import MAX_FRAME, MotData, read_mot, write_mot
from safeland.dynamic.track.registry import TRACKERS, create_tracker
from safeland.dynamic.track.tracker import MultiObjectTracker, Tracks, run_tracker_on_mot

__all__ = [
    "TRACKERS",
    "create_tracker",
    "MultiObjectTracker",
    "Tracks",
    "MAX_FRAME",
    "MotData",
    "read_mot",
    "write_mot",
    "evaluate_mot",
    "evaluate_mot_files",
    "warp_tracklets",
    "warp_box_xyxy",
    "follow_unproven_tracklets",
    "homography_jacobian",
    "run_tracker_on_mot",
]
