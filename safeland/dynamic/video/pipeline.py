"""`VideoSafety`: the one wiring of the dynamic chain (thesis Ch. 5) over a drone's video, frame by frame.

    from safeland.dynamic.video import VideoSafety
    vs = VideoSafety(gsd_m=0.03, fps=25, landing=dict(footprint_m=0.5, margin_m=0.5))
    for rgb in frames:
        result = vs.update(rgb)        # FrameResult: motion, detections, tracks, forecasts, map, site, timings

Each frame goes through: detection (`safeland.dynamic.detect.Detector`) -> ego-motion with the detections masked
(`safeland.dynamic.egomotion.EgoMotion`) -> tracking with camera-motion compensation (`safeland.dynamic.track.MultiObjectTracker`)
-> forecasting, at the forecaster's 2.5 samples per second (`safeland.dynamic.corridors.DynamicSafety.observe`) -> the
static map (`safeland.static.predictor.Predictor`), refreshed every `static_every` frames and carried and smoothed
between refreshes (`static.StaticMapCarrier`) -> the dynamic map (`safeland.dynamic.corridors.apply_dynamic`) -> the landing
site with hysteresis (`sites.SiteKeeper`, the one `select_sites` call in `sites.choose_sites`).

Maps are made on a "map grid": the frame scaled so that its long side is `map_px` (default 640; a 1280x720
frame gives 640x360 maps). Detections, tracks and forecasts are in frame pixels; sites are in map-grid pixels
(`FrameResult.to_frame_px` converts).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from typing import Iterator

import cv2
import numpy as np

from safeland.dynamic.corridors import DynamicSafety, apply_dynamic
from safeland.dynamic.egomotion import CameraMotion, EgoMotion, boxes_to_mask, map_points
from safeland.errors import SafelandError
from safeland.dynamic.track import MultiObjectTracker, Tracks
from safeland.dynamic.track.registry import detector_thresholds
from safeland.types import LandingSite, SafetyMap, check_gsd, in_range
from safeland.dynamic.video.carry import DetectionCarrier
from safeland.dynamic.video.sites import SiteDecision, SiteKeeper, choose_sites
from safeland.dynamic.video.static import StaticMapCarrier

FORECAST_FPS = 2.5  # the forecasters' sample rate
# detect_every="auto" runs the detector at this rate or faster: every 2nd frame of 25-30 fps video, every frame
# below 25 fps. On the MOT15 TUD sequences (25 fps) every 2nd frame cost ByteTrack about 1 MOTA point
# (benchmarks/detect_every_tracking.py, docs/video.md) and gave the chain 1.2-1.5x the frames per second.
AUTO_DETECTION_HZ = 12.5
STAGES = ("detect", "egomotion", "track", "forecast", "static", "dynamic", "sites")
# Body radius per detector class, metres: what a corridor is drawn around (a person, a bike, a car, a bus).
DEFAULT_RADIUS_M = {"person": 0.5, "two_wheeler": 1.0, "vehicle": 2.5, "large_vehicle": 4.0}
DEFAULT_LANDING = {"mode": "nominal"}  # footprint and margin: the library's defaults (LandingSpec)


@dataclass
class Forecasts:
    """The tracks' forecasts at one frame, frame pixels: rows in the order of `ids`."""

    ids: np.ndarray  # (N,)
    positions_px: np.ndarray  # (N, 2) current box centres
    mean_px: np.ndarray  # (N, T, 2) forecast centres (T = 0 with no forecaster)
    sigma_px: np.ndarray  # (N, T) per-step error std per axis (zeros where a track has no forecast yet)
    class_names: list[str] = field(default_factory=list)
    # detections not (yet) in a confirmed track: drawn where they stand (a new agent is unsafe before the tracker
    # confirms it)
    untracked_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    untracked_classes: list[str] = field(default_factory=list)


@dataclass
class FrameResult:
    """What `VideoSafety.update` returns for one frame."""

    index: int  # 0-based frame index
    t: float  # time, s
    motion: CameraMotion
    detections: object  # supervision.Detections (frame pixels)
    tracks: Tracks  # confirmed tracks (frame pixels)
    forecasts: Forecasts
    map: SafetyMap  # the dynamic map (map grid)
    static_map: SafetyMap  # the static map it was drawn into (map grid; carried and smoothed)
    static_refreshed: bool  # the model ran on this frame
    site: LandingSite | None  # map-grid pixels
    refusal: str | None
    switched: bool
    site_event: str  # safeland.dynamic.video.sites.EVENTS: kept, new, unacceptable, better, best, refused
    site_score: float  # mean safety score in the site's footprint (NaN without a site)
    timings_ms: dict[str, float]
    map_scale: float  # map-grid pixels per frame pixel
    detected: bool = True  # this frame's own detections were used (the detector's or given ones); False: carried

    def to_frame_px(self, xy) -> np.ndarray:
        """Map-grid (x, y) -> frame (x, y) pixels (pixel centres)."""
        return (np.asarray(xy, np.float64) + 0.5) / self.map_scale - 0.5


MIN_FPS, MAX_FPS = 0.1, 1000.0  # a frame every 10 s (a walker moves 14 m: nothing to track) .. high-speed cameras
MAX_AGENT_RADIUS_M = 100.0  # a bus is 4 m; the corridor of a wider "agent" would cover any map
MAX_Z = 10.0  # corridor half-width in sigmas: a normal error beyond 10 sigma has probability 1e-23
LANDING_FIELDS = ("footprint_m", "footprint_px", "margin_m", "mode", "min_rank", "min_confidence", "top_k", "weights")


def _check_arguments(gsd_m, fps, landing, choose_site, radius_m, z, falloff_m, zooms) -> tuple:
    """VideoSafety's physical arguments, checked before any work (issue 32; the bands in docs/reliability.md):
    (gsd_m, fps, landing, radius_m, z, zooms)."""
    from safeland.landing import LandingSpec
    from safeland.static.predictor import check_zooms

    gsd_m = check_gsd("gsd_m", gsd_m)
    fps = in_range("fps", fps, MIN_FPS, MAX_FPS, "a positive number of frames per second",
                   why="from a frame every 10 s to high-speed cameras")
    landing = dict(DEFAULT_LANDING if landing is None else landing)
    unknown = sorted(set(landing) - set(LANDING_FIELDS))
    if unknown:
        raise SafelandError(f"landing has unknown field(s) {unknown}: give LandingSpec fields but the ground scale "
                            f"({', '.join(LANDING_FIELDS)}); the scale is gsd_m")
    if choose_site:  # checked at the frames' scale; the map grid is coarser still for frames above map_px
        LandingSpec(gsd_m=gsd_m, **{k: v for k, v in landing.items() if v is not None})
    radius_m = dict(DEFAULT_RADIUS_M if radius_m is None else radius_m)
    for name, r in radius_m.items():
        in_range(f"radius_m[{name!r}]", r, 0.0, MAX_AGENT_RADIUS_M, "a positive number of metres", lo_open=True,
                 why="an agent's body radius")
    z = in_range("z", z, 0.0, MAX_Z, "a positive number of forecast sigmas", lo_open=True)
    if falloff_m is not None:
        in_range("falloff_m", falloff_m, 0.0, MAX_AGENT_RADIUS_M, "a number of metres")
    return gsd_m, fps, landing, radius_m, z, check_zooms(zooms)


class VideoSafety:
    """Dynamic safety maps and a stable landing site over a nadir video, one `update` per frame.

    Args:
        gsd_m: ground metres per frame pixel (nadir camera).
        fps: frames per second of the video (the forecaster samples it at 2.5 per second).
        detector: a `safeland.dynamic.detect.Detector`, a detector path, or "default" (the shipped one).
        predictor: the static safety model: a `safeland.static.predictor.Predictor`, a model path, "default", or None
            (all ground safe: only the agents decide).
        backend: "torch" or "onnx", for a detector or predictor given by path.
        forecaster: "seq2seq" (the shipped forecaster by class with its scene memory: each track forecast by
            the network of its detector class, `safeland.dynamic.forecast.classes`), "current" (each agent a disc where
            it stands), "none" (agents not drawn: the static map alone), or a `LiveForecaster`.
        class_forecasters: with "seq2seq", detector class -> forecaster checkpoint (None = the default network
            for that class), replacing or adding to the shipped per-class forecasters.
        tracker: a `safeland.dynamic.track.TRACKERS` key. With a detector, its score thresholds are the detector's
            (`safeland.dynamic.track.registry.detector_thresholds`).
        static_every: run the static model every N frames (carried through the homography in between).
        smoothing: weight of the past in the static map's exponential average, [0, 1) (0: none).
        hysteresis: keep the site while acceptable (False: the best site of every frame).
        landing: `LandingSpec` fields but the ground scale (footprint_m, margin_m, mode, min_rank, min_confidence, top_k).
        choose_site: False = no site stage (a caller that chooses sites itself, or only wants the maps).
        static_camera: the camera does not move: no ego-motion (identity homographies).
        map_px: long side of the map grid, pixels.
        radius_m: body radius per detector class name, metres (classes not listed: "person"'s).
        z, falloff_m: corridor width in forecast sigmas, and the moderately-safe band, as `DynamicSafety`.
        det_conf, slice_px: detector confidence threshold and slice size (None = whole frame only).
        zooms: working-resolution factors of the static map (`Predictor.predict_cautious`); (1,) = one pass.
        threads: torch / onnxruntime threads for models loaded here.
        detect_every: run the detector on every N-th frame only, carrying detections and tracks through the
            frames in between (`safeland.dynamic.video.carry`); 1 = every frame; "auto" (default) = the largest N that
            keeps `AUTO_DETECTION_HZ` detections a second (`auto_detect_every`). The tracker then steps on
            detection frames only. Frames the forecaster samples, frames with unreliable camera motion and the
            first frame of a camera reference are always detected.
        overlap: run what needs no detections in worker threads while the detector runs: the static model on
            the frames its schedule refreshes, and the previous frame's share of the ego-motion estimate
            (`EgoMotion.prepare`). The same results; `timings_ms` then counts what is left to wait for in each
            stage. False: one stage after the other.
    """

    def __init__(self, gsd_m: float, fps: float, *, detector="default", predictor="default", backend: str = "torch",
                 forecaster="seq2seq", tracker: str = "bytetrack", static_every: int = 10, smoothing: float = 0.5,
                 hysteresis: bool = True, landing: dict | None = None, map_px: int = 640,
                 radius_m: dict | None = None, z: float = 2.0, falloff_m: float | None = None,
                 det_conf: float | None = None, slice_px: int | None = None, zooms=(1.0,),
                 threads: int | None = None, switch_margin: float = 0.1, switch_frames: int = 5,
                 choose_site: bool = True, static_camera: bool = False, class_forecasters: dict | None = None,
                 detect_every: int | str = "auto", overlap: bool = True):
        self.gsd_m, self.fps, self.landing, self.radius_m, z, self.zooms = _check_arguments(
            gsd_m, fps, landing, choose_site, radius_m, z, falloff_m, zooms)
        if not (isinstance(map_px, (int, np.integer)) and 64 <= map_px <= 8192):
            raise SafelandError(f"map_px must be an integer number of pixels in [64, 8192], got {map_px!r}")
        self.map_px = int(map_px)
        self.detector = _load_detector(detector, backend, threads, det_conf)
        self.det_conf, self.slice_px = det_conf, slice_px
        self.predictor = _load_predictor(predictor, backend, threads)
        self.step = max(1, int(round(self.fps / FORECAST_FPS)))  # video frames per forecaster sample
        self.draw_agents = forecaster != "none"
        if isinstance(forecaster, str) and forecaster not in ("seq2seq", "current", "none"):
            raise SafelandError(f"forecaster must be 'seq2seq', 'current', 'none' or a LiveForecaster, got {forecaster!r}")
        if class_forecasters and forecaster != "seq2seq":
            raise SafelandError("class_forecasters go with forecaster='seq2seq' (the forecaster by class)")
        if forecaster == "seq2seq":
            from safeland.dynamic.forecast.classes import load_class_forecaster
            from safeland.dynamic.forecast.live import LiveForecaster

            forecaster = LiveForecaster(load_class_forecaster(by_class=class_forecasters), gsd_m=self.gsd_m,
                                        frame_step=self.step)
        # "none" builds the light "current" forecaster (never used: nothing is drawn), not the seq2seq model
        self.dynamic = DynamicSafety(gsd_m=self.gsd_m, frame_step=self.step, z=z,
                                     forecaster="current" if forecaster == "none" else forecaster)
        self.z, self.falloff_m = float(z), falloff_m
        if detect_every == "auto":
            detect_every = auto_detect_every(self.fps)
        if isinstance(detect_every, bool) or not (isinstance(detect_every, (int, np.integer)) and detect_every >= 1):
            raise SafelandError(f"detect_every must be an integer >= 1 frames or 'auto', got {detect_every!r}")
        self.detect_every = int(detect_every)
        self.carrier = DetectionCarrier()
        self.tracker_name = tracker
        conf = det_conf if det_conf is not None else getattr(self.detector, "conf", None)
        thresholds = {} if conf is None else detector_thresholds(tracker, conf)
        # the tracker steps on detection frames: its frame rate (which sets how long a lost track is kept) is theirs
        self.tracker = MultiObjectTracker(tracker, frame_rate=max(1, int(round(self.fps / self.detect_every))),
                                          **thresholds)
        self.ego = None if static_camera else EgoMotion()
        self.choose_site = bool(choose_site)
        self.static = StaticMapCarrier(every=static_every, smoothing=smoothing)
        self.keeper = SiteKeeper(hysteresis=hysteresis, switch_margin=switch_margin, switch_frames=switch_frames)
        self.overlap = bool(overlap)
        self._worker = None  # the thread the static model runs in (made on first use)
        self.index = -1
        self._shape: tuple[int, int] | None = None
        self._forecast_ref: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # id -> (mean, sigma) reference px
        self._forecast_reference = None
        self._last_boxes = np.zeros((0, 4))  # the previous frame's detection boxes
        self._ahead = None  # (next frame, future of its detections) started by `update(..., next_frame=...)`

    # ------------------------------------------------------------------------------------------- geometry
    def _grid(self, h: int, w: int) -> tuple[tuple[int, int], float, np.ndarray]:
        s = min(1.0, self.map_px / max(h, w))
        shape = (max(8, int(round(h * s))), max(8, int(round(w * s))))
        sx, sy = shape[1] / w, shape[0] / h
        # frame pixel centres -> map-grid pixel centres (the cv2.resize convention)
        S = np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1.0]])
        return shape, float(sx), S

    # ------------------------------------------------------------------------------------------- update
    def update(self, frame_rgb: np.ndarray, t: float | None = None, detections=None,
               tracks: Tracks | None = None, refresh_static: bool = False, next_frame=None) -> FrameResult:
        """Advance one frame.

        Args:
            frame_rgb: uint8 RGB (H, W, 3); every frame of one video has one size.
            t: its time in seconds (default index / fps).
            detections: `supervision.Detections` to use instead of running the detector (ground truth, or a
                detector run elsewhere).
            tracks: `Tracks` to use instead of detecting and tracking (a tracker's output, e.g. a MOT file).
            refresh_static: run the static model on this frame whatever the schedule.
            next_frame: the video's next frame, when the caller has it already (`run` does). With `overlap`, its
                detection then starts in a worker thread as soon as this frame's is done, and runs while this
                frame's later stages do; the next `update` uses it if it is given that same array. Same results.
        """
        import supervision as sv

        rgb = self._accept_frame(frame_rgb)
        h, w = rgb.shape[:2]
        ahead, self._ahead = self._ahead, None
        prefetched = ahead[1] if ahead is not None and ahead[0] is frame_rgb else None
        self.index += 1
        k = self.index
        t = k / self.fps if t is None else float(t)
        grid, scale, S = self._grid(h, w)
        ms: dict[str, float] = {}
        clock = time.perf_counter()

        def lap(stage: str) -> None:
            nonlocal clock
            now = time.perf_counter()
            ms[stage] = ms.get(stage, 0.0) + 1000.0 * (now - clock)
            clock = now

        early, prepared = self._start_early_work(k, rgb, grid, tracks)
        detecting = tracks is None and detections is None
        if detecting and self.detector is None:
            raise SafelandError("VideoSafety was built without a detector; pass detections= to update")
        skip = detecting and prefetched is None and self._may_skip_detection(k)
        if tracks is not None:
            dets = sv.Detections(xyxy=np.asarray(tracks.boxes_xyxy, np.float32).reshape(-1, 4)) if len(tracks) \
                else sv.Detections.empty()
        elif skip:
            dets = None  # carried once the camera motion is known
        elif detections is None:
            dets = prefetched.result() if prefetched is not None else self._detect(rgb)
        else:
            dets = detections if len(detections) else sv.Detections.empty()
        # a frame without detection masks the previous frame's boxes out of the ego-motion estimate
        boxes = self._last_boxes if skip else np.asarray(dets.xyxy, np.float64).reshape(-1, 4)
        if next_frame is not None and detecting and self.overlap and \
                self._detection_scheduled(k + 1, self.carrier.frame if skip else k):
            self._ahead = (next_frame, self._worker.submit(self._detect, np.asarray(next_frame)))
        lap("detect")
        if self.ego is None:
            motion = CameraMotion(frame_index=k, H_prev_to_cur=np.eye(3), H_ref_to_cur=np.eye(3), reference_index=0,
                                  reliable=k > 0)
        else:
            if prepared is not None:
                prepared.result()
            motion = self.ego.update(rgb, mask=boxes_to_mask(boxes, (h, w), pad_px=4) if len(boxes) else None)
        lap("egomotion")
        if skip and not motion.reliable:  # nothing can be carried into this frame: detect after all
            skip = False
            dets = self._detect(rgb)
            lap("detect")
        if skip:
            self.carrier.advance(motion)
            dets, tracks = self.carrier.carried(k, motion)
        elif tracks is None:
            boxes = np.asarray(dets.xyxy, np.float64).reshape(-1, 4)
            scores = None if dets.confidence is None else np.asarray(dets.confidence, np.float64)
            cids = None if dets.class_id is None else np.asarray(dets.class_id, np.int64)
            # the camera motion since the tracker's last step (H_since is the identity unless frames were skipped)
            since = motion.H_prev_to_cur @ self.carrier.H_since
            tracks = self.tracker.update(boxes, scores, cids, homography=since if motion.reliable else None)
            self.carrier.detected(k, dets, tracks, motion)
        self._last_boxes = np.asarray(dets.xyxy, np.float64).reshape(-1, 4)
        lap("track")
        forecasts = self._forecast(k, tracks, motion, self._class_names(dets, tracks))
        self._add_untracked(forecasts, dets, tracks)
        lap("forecast")
        H_ref_map = S @ motion.H_ref_to_cur @ np.linalg.inv(S)
        refreshed = refresh_static or self.static.needs_refresh(motion)
        new = None if early is None else early.result()  # due frames always refresh (needs_refresh)
        if refreshed:
            static = self.static.refresh(new if new is not None else self._static_map(rgb, grid), motion, H_ref_map)
        else:
            static = self.static.carry(motion, H_ref_map, grid)
        lap("static")
        dyn = self.dynamic_map(static, forecasts) if self.draw_agents else static
        lap("dynamic")
        decision = SiteDecision(None, None, False, float("nan"), "refused")
        if self.choose_site:
            selection = choose_sites(dyn, self.gsd_m / scale, self.landing)
            H_prev_map = S @ motion.H_prev_to_cur @ np.linalg.inv(S) if motion.reliable else None
            decision = self.keeper.update(selection, dyn, H_prev_map)
        lap("sites")
        return FrameResult(index=k, t=t, motion=motion, detections=dets, tracks=tracks, forecasts=forecasts, map=dyn,
                           static_map=static, static_refreshed=refreshed, site=decision.site,
                           refusal=decision.refusal, switched=decision.switched, site_event=decision.event,
                           site_score=decision.score,
                           timings_ms=ms, map_scale=scale, detected=not skip)

    def _accept_frame(self, frame_rgb) -> np.ndarray:
        """The frame as a uint8 RGB array of at least 32x32 pixels and of the video's one size."""
        rgb = np.asarray(frame_rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or min(rgb.shape[:2]) < 32:
            raise SafelandError(f"frame {self.index + 1}: expected a uint8 RGB (H, W, 3) frame of at least 32x32 "
                                f"pixels, got {rgb.dtype} {rgb.shape}")
        h, w = rgb.shape[:2]
        if self._shape is not None and (h, w) != self._shape:
            raise SafelandError(f"frame {self.index + 1} is {w}x{h} but earlier frames are "
                                f"{self._shape[1]}x{self._shape[0]}; a video has one frame size")
        self._shape = (h, w)
        return rgb

    def _start_early_work(self, k: int, rgb: np.ndarray, grid, tracks):
        """Work that needs no detections, started in worker threads so that it runs while the detector does
        (onnxruntime and OpenCV release the GIL): the static model on the frames its schedule refreshes, and the
        previous frame's share of the ego-motion estimate. Same results as one stage after the other.
        Returns the two futures (None where nothing was started)."""
        early = prepared = None
        if self.overlap:
            if self._worker is None:
                from concurrent.futures import ThreadPoolExecutor

                self._worker = ThreadPoolExecutor(max_workers=3, thread_name_prefix="safeland-video")
            if self.predictor is not None and self.static.due(k):
                early = self._worker.submit(self._static_map, rgb, grid)
            if self.ego is not None and tracks is None:
                prepared = self._worker.submit(self.ego.prepare)
        return early, prepared

    def run(self, frames) -> Iterator[tuple[np.ndarray, FrameResult]]:
        """`update` over a video's frames (any iterable of uint8 RGB arrays), yielding (frame, result) in order.
        One frame is read ahead, so that its detection runs while the current frame's later stages do
        (`update(..., next_frame=...)`). An error reading a frame comes out after the frames before it."""
        it = iter(frames)
        current = next(it, None)
        while current is not None:
            try:
                following = next(it, None)
            except BaseException:
                yield current, self.update(current)
                raise
            yield current, self.update(current, next_frame=following)
            current = following

    # ------------------------------------------------------------------------------------------- stages
    def _detect(self, rgb: np.ndarray):
        return self.detector.detect(rgb, conf=self.det_conf, slice_px=self.slice_px)

    def _detection_scheduled(self, k: int, last: int | None) -> bool:
        """Whether the `detect_every` schedule detects frame `k` when the last detection frame is `last`: every
        frame with N = 1; else N frames after the last one, and the frames the forecaster samples (forecasts
        start from detections)."""
        if self.detect_every == 1 or last is None or k - last >= self.detect_every:
            return True
        return self.draw_agents and not isinstance(self.dynamic.forecaster, str) and k % self.step == 0

    def _may_skip_detection(self, k: int) -> bool:
        """Whether frame `k` may carry the last detections instead of running the detector: the schedule does
        not detect it and the camera keeps the last detection frame's reference (unreliable motion into this
        frame is checked once it is known)."""
        c = self.carrier
        if self._detection_scheduled(k, c.frame):
            return False
        return self.ego is None or self.ego.reference_index == c.reference

    def _class_names(self, dets, tracks: Tracks) -> list[str]:
        """Each track's detector class name: its detection's, else its class id's (a track without one: person)."""
        from safeland.dynamic.detect import CLASSES

        names = dets.data.get("class_name") if hasattr(dets, "data") else None
        classes = self.detector.classes if self.detector is not None else CLASSES
        out = []
        for d, c in zip(tracks.det_index, tracks.class_ids):
            if names is not None and len(names) > int(d):
                out.append(str(names[int(d)]))
            elif 0 <= int(c) < len(classes):
                out.append(classes[int(c)])
            else:
                out.append("person")
        return out

    def _forecast(self, k: int, tracks: Tracks, motion: CameraMotion, names: list[str]) -> Forecasts:
        """Forecasts of the current tracks. The forecaster runs on every `step`-th frame; its forecasts are kept
        in the camera's reference frame and carried into the frames in between."""
        b = tracks.boxes_xyxy
        ids = tracks.ids.astype(np.int64)
        centres = 0.5 * (b[:, :2] + b[:, 2:]) if len(b) else np.zeros((0, 2))
        if motion.reference_index != self._forecast_reference:
            self._forecast_ref.clear()  # kept in a reference that is lost
            self._forecast_reference = motion.reference_index
        horizon = 0
        if self.draw_agents and not isinstance(self.dynamic.forecaster, str):
            horizon = int(self.dynamic.forecaster.pred_len)
            if k % self.step == 0:
                with _one_torch_thread():
                    fc = self.dynamic.observe(k, ids, centres, motion=motion, classes=names)
                to_ref = np.linalg.inv(motion.H_ref_to_cur)
                sig = _sigma_rows(fc.sigma, len(ids), horizon)
                alive = set(ids.tolist())
                self._forecast_ref = {i: v for i, v in self._forecast_ref.items() if i in alive}
                for row, i in enumerate(ids):
                    self._forecast_ref[int(i)] = (map_points(to_ref, fc.mean[row]), sig[row])
        mean = np.repeat(centres[:, None, :], horizon, axis=1) if horizon else np.zeros((len(ids), 0, 2))
        sigma = np.zeros((len(ids), horizon))
        for row, i in enumerate(ids):
            kept = self._forecast_ref.get(int(i))
            if kept is not None:
                mean[row] = map_points(motion.H_ref_to_cur, kept[0])
                sigma[row] = kept[1]
        # a forecast mapped beyond the horizon of the homography stays where the agent is
        bad = ~np.isfinite(mean).all(axis=(1, 2)) if len(ids) else np.zeros(0, bool)
        mean[bad] = centres[bad][:, None, :]
        return Forecasts(ids=ids, positions_px=centres, mean_px=mean, sigma_px=sigma, class_names=names)

    def _add_untracked(self, fc: Forecasts, dets, tracks: Tracks) -> None:
        rows = np.setdiff1d(np.arange(len(dets)), tracks.det_index)
        if not len(rows):
            return
        b = np.asarray(dets.xyxy, np.float64)[rows]
        fc.untracked_px = 0.5 * (b[:, :2] + b[:, 2:])
        names = dets.data.get("class_name")
        fc.untracked_classes = [str(names[r]) if names is not None and len(names) > r else "person" for r in rows]

    def _static_map(self, rgb: np.ndarray, grid: tuple[int, int]) -> SafetyMap:
        """The model's map of the whole frame (the model resizes it to its own working size, as `safeland map`
        does), brought to the map grid."""
        h, w = grid
        if self.predictor is None:
            return SafetyMap(score=np.ones(grid, np.float32), ranks=np.full(grid, 4, np.uint8),
                             confidence=np.ones(grid, np.float32))
        if tuple(self.zooms) == (1.0,):
            m = self.predictor.predict(rgb)
        else:
            m = self.predictor.predict_cautious(rgb, zooms=self.zooms)
        if m.shape == grid:
            return m

        def area(a):
            return None if a is None else cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA)

        ranks = None if m.ranks is None else cv2.resize(m.ranks, (w, h), interpolation=cv2.INTER_NEAREST)
        return SafetyMap(score=area(m.score), ranks=ranks, confidence=area(m.confidence), levels=m.levels)

    def dynamic_map(self, static: SafetyMap, fc: Forecasts) -> SafetyMap:
        """The agents' corridors (`fc`, frame pixels) drawn into a static map of this video's map grid (what
        `update` does; for a caller with a static map of its own), one pass per body radius."""
        if self._shape is None:
            raise SafelandError("dynamic_map needs the frame size: call update with a frame first")
        if not len(fc.ids) and not len(fc.untracked_px):
            return static
        grid, scale, S = self._grid(*self._shape)
        if static.shape != grid:
            raise SafelandError(f"dynamic_map: the static map is {static.shape[1]}x{static.shape[0]} but this "
                                f"video's map grid is {grid[1]}x{grid[0]}")
        # untracked detections join as agents whose forecast stays where they are (a disc), so that each body
        # radius costs one drawing pass (three distance transforms of the map)
        steps = fc.mean_px.shape[1]
        positions = np.vstack([fc.positions_px, fc.untracked_px])
        paths = np.concatenate([fc.mean_px, np.repeat(fc.untracked_px[:, None, :], steps, axis=1)])
        sigma = np.vstack([fc.sigma_px, np.zeros((len(fc.untracked_px), steps))]) * scale
        names = list(fc.class_names) + list(fc.untracked_classes)
        pos = map_points(S, positions)
        mean = map_points(S, paths.reshape(-1, 2)).reshape(paths.shape)
        map_gsd = self.gsd_m / scale
        person = self.radius_m.get("person", 0.5)
        radii = np.array([self.radius_m.get(n, person) for n in names])
        falloff = None if self.falloff_m is None else self.falloff_m / map_gsd
        out = static
        for r in np.unique(radii):
            rows = radii == r
            out = apply_dynamic(out, pos[rows], mean[rows], sigma[rows], radius_px=r / map_gsd, z=self.z,
                                falloff_px=falloff)
        return out


def auto_detect_every(fps: float) -> int:
    """The detector's frame interval for `detect_every="auto"`: the largest N with fps / N >= `AUTO_DETECTION_HZ`
    (1 below that rate): 25 or 30 fps -> 2, 50 or 60 fps -> 4, 5 fps -> 1."""
    return max(1, int(float(fps) / AUTO_DETECTION_HZ + 1e-9))


@contextlib.contextmanager
def _one_torch_thread():
    """The forecaster's small LSTMs on one thread: 60 ms instead of 340 ms for 7 agents on this 2-core machine
    (a shared thread pool costs more than it gives at that size)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _sigma_rows(sigma, n: int, steps: int) -> np.ndarray:
    if sigma is None:
        return np.zeros((n, steps))
    s = np.asarray(sigma, np.float64)
    return np.broadcast_to(s if s.ndim == 2 else s[None], (n, steps)).copy()


def _load_detector(detector, backend: str, threads, conf):
    if detector is None:
        return None
    if hasattr(detector, "detect"):
        return detector
    from safeland.dynamic.detect import Detector

    kw = {} if conf is None else {"conf": conf}
    return Detector.load(detector, backend=backend, threads=threads, **kw)


def _load_predictor(predictor, backend: str, threads):
    if predictor is None or str(predictor) == "none":
        return None
    if hasattr(predictor, "predict"):
        p = predictor
    else:
        from safeland.static.predictor import Predictor

        p = Predictor.load(predictor, backend=backend, threads=threads)
    if p.input_mode != "rgb" or p.levels != 5:
        raise SafelandError(f"static model {p.name or predictor}: the video pipeline needs an RGB model with 5 ranks "
                            f"(OR-SLZNet or SEG-SLZNet), got a {p.input_mode}-mode model with {p.levels} levels")
    return p
