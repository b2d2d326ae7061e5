"""Video: the dynamic safety chain over a drone's video, and `safeland video`'s readers and writers.

- `pipeline`: `VideoSafety(...).update(frame_rgb, t=None) -> FrameResult`, the one wiring of ego-motion,
  detection, tracking, forecasting, the static and dynamic maps and the landing site.
- `static`: `StaticMapCarrier`, the static map refreshed every N frames, carried and smoothed in between.
- `carry`: `DetectionCarrier`, detections and tracks carried through the frames that skip the detector
  (`detect_every`).
- `sites`: `choose_sites` (the one `select_sites` call) and `SiteKeeper` (site hysteresis).
- `sources`: `open_video(INPUT)`: frames from a video file, a folder of frames, a camera or a stream.
- `outputs`: the annotated picture, frames.jsonl records, the report.

See docs/video.md.

May import: everything below `training`: the other stages of the video chain, `static` and `landing`.
"""

from safeland.dynamic.video.carry import DetectionCarrier
from safeland.dynamic.video.pipeline import (AUTO_DETECTION_HZ, DEFAULT_RADIUS_M, FORECAST_FPS, STAGES, FrameResult, Forecasts,
                                     VideoSafety, auto_detect_every)
from safeland.dynamic.video.sites import SiteDecision, SiteKeeper, choose_sites
from safeland.dynamic.video.static import StaticMapCarrier

__all__ = ["VideoSafety", "FrameResult", "Forecasts", "STAGES", "FORECAST_FPS", "DEFAULT_RADIUS_M",
           "StaticMapCarrier", "SiteKeeper", "SiteDecision", "choose_sites", "DetectionCarrier", "AUTO_DETECTION_HZ",
           "auto_detect_every"]
