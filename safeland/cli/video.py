"""`safeland video INPUT --out DIR`: dynamic safety maps and a stable landing site over a drone's video.

INPUT is a video file, a folder of frames, a camera index or a stream URL. Every frame goes through
`safeland.dynamic.video.VideoSafety` (detection, ego-motion, tracking, forecasting, static and dynamic maps, site with
hysteresis). Writes DIR/video.mp4 (annotated), DIR/frames.jsonl (one record per frame, schema
safeland/schemas/video-frames-v1.json), DIR/tracks.txt (MOTChallenge), DIR/summary.json (how the input ended) and
DIR/report.md with report.png, all under temporary names renamed into place together at the end
(`safeland.dynamic.video.outputs.VideoRecorder`; docs/reliability.md, "Video outputs (issue 32)").
"""

from __future__ import annotations

import argparse
import signal
import sys
from contextlib import contextmanager, suppress

from safeland.cli.numbers import COUNT, FRACTION, THREADS, number

# = safeland.dynamic.video.outputs.OUTPUTS (not imported here: `safeland --help` stays fast)
OUTPUTS = ("video.mp4", "frames.jsonl", "tracks.txt", "report.md", "report.png", "summary.json")
EXIT_INCOMPLETE = 3  # the input ended early: a truncated file, a live input that stalled or ended
EXIT_STATUS = {"complete": 0, "stopped": 0, "truncated": EXIT_INCOMPLETE, "stalled": EXIT_INCOMPLETE,
               "ended": EXIT_INCOMPLETE}
EPILOG = ("Outputs appear together when the run ends; a run that fails leaves none of them and an earlier run's "
          "untouched. Exit status: 0 done (also a live input stopped with Ctrl-C); 2 a bad input or option, nothing "
          f"written; {EXIT_INCOMPLETE} the input ended early (a truncated file: fewer frames than its container "
          "promises; a live input that stalled or stopped sending frames), the outputs cover the frames read; "
          "130 / 143 interrupted by SIGINT (Ctrl-C) / SIGTERM, the outputs cover the frames done. summary.json "
          "gives the status and the frames promised and read (docs/video.md).")


def register(subparsers) -> None:
    from safeland.cli.sites import add_site_arguments

    p = subparsers.add_parser(
        "video", help="dynamic safety maps and a stable landing site over a drone video (file, frames, camera)",
        epilog=EPILOG,
        description="Runs detection, ego-motion, tracking, forecasting, the static and dynamic safety maps and "
                    "landing-site selection with hysteresis on every frame of INPUT (a video file, a folder of "
                    "frames, a camera index or a stream URL; Ctrl-C ends a live input cleanly). Writes "
                    f"{', '.join(OUTPUTS)} into --out. Nadir views: the ground scale comes from --gsd-m, or "
                    "--altitude-m with --fov-deg.")
    p.add_argument("input", metavar="INPUT", help="video file, folder of frames, camera index (0) or stream URL")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--fps", type=number(0.1, 1000), default=None,  # = sources.MIN_FPS, MAX_FPS
                   help="frames per second of INPUT, in [0.1, 1000] (default: the video's own; needed for a folder "
                        "of frames)")
    p.add_argument("--static-every", type=COUNT, default=10, metavar="N",
                   help="run the static safety model every N frames, carrying its map in between (default 10)")
    p.add_argument("--detect-every", type=_detect_every, default="auto", metavar="N",
                   help="run the detector every N frames, carrying detections and tracks in between with the camera "
                        "motion and each track's velocity; auto (default): at least 12.5 detections a second, i.e. "
                        "every 2nd frame of 25-30 fps video, every frame below 25 fps; 1 = every frame (docs/video.md)")
    p.add_argument("--model", default="default",
                   help="static safety model: default, a checkpoint, an exported .onnx, or 'none' (all ground safe)")
    p.add_argument("--detector", default="default", help="detector: default, a checkpoint or an exported .onnx")
    p.add_argument("--backend", default="torch", choices=("torch", "onnx"), help="runtime of both models")
    p.add_argument("--det-conf", type=number(0, 1, lo_open=True), default=None, help="detector confidence threshold (default: its own)")
    p.add_argument("--slice-px", type=number(64, 4096, integer=True), default=None, help="also detect in native slices of this size (slow)")
    p.add_argument("--forecaster", default="seq2seq", choices=("seq2seq", "current", "none"),
                   help="seq2seq: shipped forecaster by class; current: agents where they stand; none: agents not drawn")
    p.add_argument("--class-forecaster", action="append", default=[], metavar="CLASS=CHECKPOINT",
                   help="with --forecaster seq2seq: forecast agents of this detector class (person, two_wheeler, "
                        "vehicle, large_vehicle) with this forecaster checkpoint ('default' = the default network); "
                        "repeatable")
    p.add_argument("--tracker", default="bytetrack", help="tracker (see safeland track)")
    p.add_argument("--map-px", type=number(32, 8192, integer=True), default=640, help="long side of the working maps, pixels (default 640)")
    p.add_argument("--smoothing", type=FRACTION, default=0.5,
                   help="weight of the past in the static map's temporal average, [0, 1) (default 0.5; 0 = none)")
    p.add_argument("--no-hysteresis", action="store_true", help="take the best site of every frame")
    p.add_argument("--max-frames", type=COUNT, default=None, help="stop after this many frames")
    p.add_argument("--threads", type=THREADS, default=None,
                   help="threads of the models (at most the CPUs this process may use)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_site_arguments(p)
    for action in p._actions:  # every frame gets a site here: --sites is implied
        if action.dest == "sites":
            action.help = argparse.SUPPRESS
        if action.dest == "zooms":
            action.help = ("static map at these working-resolution factors, merged cautiously (default 1 at video "
                           "rate; 1,2 as map --sites costs about 4x the static stage)")
    p.set_defaults(zooms="1")
    p.set_defaults(func=handler)


def _detect_every(text: str):
    """--detect-every: 'auto' or a whole number of frames >= 1."""
    return text if text == "auto" else COUNT(text)


def _landing(args) -> dict:
    from safeland.errors import SafelandError

    if args.footprint_px is not None:
        raise SafelandError("safeland video takes the footprint in metres: pass --footprint-m (the ground scale "
                            "is known)")
    return {"footprint_m": args.footprint_m, "margin_m": args.margin_m,
            "mode": args.mode, "min_rank": args.min_rank, "min_confidence": args.min_confidence, "top_k": args.top_k}


def annotate(rgb, res):
    """The annotated frame: dynamic ranks tinted, forecast paths, tracked boxes with ids, the site or the refusal."""
    from types import SimpleNamespace

    import numpy as np
    import supervision as sv

    from safeland import viz
    from safeland.landing.picture import draw_sites
    out = draw_sites(rgb, res.map, SimpleNamespace(sites=[res.site] if res.site is not None else [],
                                                   refusal=res.refusal))
    fc = res.forecasts
    if len(fc.ids):
        out = viz.draw_forecasts(out, fc.positions_px, fc.mean_px)
        tr = res.tracks
        dets = sv.Detections(xyxy=tr.boxes_xyxy.astype(np.float32), confidence=tr.scores.astype(np.float32),
                             class_id=np.maximum(tr.class_ids, 0), tracker_id=tr.ids)
        dets.data["class_name"] = np.array(fc.class_names, dtype=object)
        out = viz.draw_detections(out, dets)
    return out


class _Stop(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised where the run works (a KeyboardInterrupt: library code lets it through)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _StopSignals:
    """SIGINT and SIGTERM while the run works: raised as `_Stop` in the main thread, except inside `deferred()`
    (a frame's outputs are being written: the stop waits for the end of the block) and after `hold()` (the outputs
    are being finished: the signal is noted, the run ends as it would have). Installed in the main thread only."""

    def __init__(self):
        self.phase, self.pending, self._old = "run", None, {}

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._on_signal)
        return self

    def __exit__(self, *exc) -> bool:
        for s, old in self._old.items():
            signal.signal(s, old)
        return False

    def _on_signal(self, signum, _frame) -> None:
        self.pending = self.pending or signum
        if self.phase == "run":
            self.phase = "hold"  # a second signal while this one unwinds is only noted
            raise _Stop(signum)

    @contextmanager
    def deferred(self):
        self.phase = "defer"
        try:
            yield
        finally:
            if self.phase == "defer":
                self.phase = "run"
        if self.pending is not None:  # a signal came during the block: stop now that the frame is whole
            self.phase = "hold"
            raise _Stop(self.pending)

    def hold(self) -> None:
        self.phase = "hold"


def handler(args: argparse.Namespace) -> int:
    import os

    if not args.debug:  # FFmpeg's own lines on a damaged file ("overread 8"): the command says what it found
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # read where OpenCV first opens a video
    with _StopSignals() as stop, _quiet_opencv(not args.debug):
        try:
            return _run(args, stop)
        except _Stop as s:  # before the outputs were opened, or before a frame was done: nothing was written
            print(f"safeland video: interrupted ({s}); nothing was written", file=sys.stderr)
            return 128 + s.signum


@contextmanager
def _quiet_opencv(quiet: bool):
    """OpenCV's log lines off while the command runs (`--debug` keeps them), its level restored after."""
    import cv2

    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    if not quiet or logging is None:
        yield
        return
    level = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_SILENT)
    try:
        yield
    finally:
        logging.setLogLevel(level)


def _prepare(args):
    """Everything checked before any output: --out, INPUT (opened), its frames' size, the frame rate, the ground
    scale and the landing options. Returns (out, source, fps, gsd, camera)."""
    from safeland.cli.dynamic import _ground_scale
    from safeland.cli.sites import camera_from_args, check_site_arguments
    from safeland.dynamic.video.outputs import check_video_size_and_fps, check_writable, existing_outputs
    from safeland.dynamic.video.sources import open_video
    from safeland.errors import SafelandError
    from safeland.io import check_out_dir, check_out_file

    out = check_out_dir(args.out)
    found = existing_outputs(out)
    if found and not args.overwrite:
        raise SafelandError(f"--out {out}: {len(found)} output file(s) already exist (first: {found[0]}); pass "
                            "--overwrite to replace them or choose another --out")
    for name in OUTPUTS:
        check_out_file(out / name)  # a folder of an output's name
    check_writable(out, "--out")
    for name, v in (("--static-every", args.static_every), ("--max-frames", args.max_frames or 1)):
        if v < 1:
            raise SafelandError(f"{name} must be >= 1, got {v}")
    source = open_video(args.input)
    fps = args.fps or source.fps
    if fps is None:
        raise SafelandError(f"INPUT {args.input}: its frame rate is unknown ({source.kind}); pass --fps")
    width, height = source.size
    check_video_size_and_fps(width, height, fps, what=f"INPUT {args.input}: its frames")
    gsd = _ground_scale(args, width, height)
    check_site_arguments(args, width, height)
    camera = camera_from_args(args, width, height) if args.mavlink else None
    return out, source, fps, gsd, camera


def _run(args, stop: _StopSignals) -> int:
    from safeland.cli.sites import parse_zooms
    from safeland.dynamic.forecast.classes import parse_class_forecasters
    from safeland.dynamic.video import VideoSafety
    from safeland.dynamic.video.outputs import VideoRecorder, input_status, run_document, summary
    from safeland.errors import SafelandError
    from safeland.io import ensure_out_dir

    out, source, fps, gsd, camera = _prepare(args)
    by_class = parse_class_forecasters(args.class_forecaster, what="--class-forecaster")
    if by_class and args.forecaster != "seq2seq":
        raise SafelandError("--class-forecaster goes with --forecaster seq2seq")
    vs = VideoSafety(gsd_m=gsd, fps=fps, detector=args.detector, predictor=args.model, backend=args.backend,
                     forecaster=args.forecaster, class_forecasters=by_class or None, tracker=args.tracker,
                     static_every=args.static_every, detect_every=args.detect_every,
                     smoothing=args.smoothing, hysteresis=not args.no_hysteresis, landing=_landing(args),
                     map_px=args.map_px, det_conf=args.det_conf, slice_px=args.slice_px,
                     zooms=parse_zooms(args.zooms), threads=args.threads)
    created = not out.exists()
    out = ensure_out_dir(out)
    try:
        with VideoRecorder(out, source.size, fps, source=str(args.input)) as rec:
            wall, signum = _process(args, source, vs, rec, camera, stop)
            records = rec.records
            if not records:  # stopped before the first frame was done: nothing to publish
                if signum:
                    raise _Stop(signum)
                raise SafelandError(f"INPUT {args.input}: no frame could be processed")
            name = signal.Signals(signum).name if signum else None
            status, message = input_status(source, len(records), name, args.max_frames)
            code = 128 + signum if status == "interrupted" else EXIT_STATUS[status]
            rec.publish(run_document(records, fps, wall, source, status, message, code, name, args.max_frames),
                        wall)
    except BaseException:
        if created:  # the folder this run made, left empty: it goes too
            with suppress(OSError):
                out.rmdir()
        raise
    s = summary(records, fps, wall)
    print(f"wrote {len(records)} frame(s) to {out}{f' ({status})' if status != 'complete' else ''}: a site at "
          f"{100 * s['availability']:.1f} % of frames, {s['site_switches']} switch(es), "
          f"{s['fps_end_to_end'] or 0:.2f} frames/s end to end ({gsd:.4f} m/px, {vs.ego.resets} ego-motion reset(s))")
    if status != "complete":
        print(f"safeland video: {'warning: ' if code == EXIT_INCOMPLETE else ''}{message}; the outputs cover the "
              f"{len(records)} frame(s) {'read' if code == EXIT_INCOMPLETE else 'done'}", file=sys.stderr)
    return code


def _process(args, source, vs, rec, camera, stop: _StopSignals) -> tuple[float, int | None]:
    """Every frame through `vs` into `rec`; returns (wall seconds, the signal that stopped it or None). Reading
    the next frame and annotating and encoding the last one run in threads beside the chain (OpenCV releases the
    GIL); one frame each way in flight, so the outputs stay in order and whole."""
    import itertools
    import time
    from concurrent.futures import ThreadPoolExecutor

    import cv2
    from tqdm import tqdm

    from safeland.dynamic.video.outputs import frame_record, mot_rows

    total = source.count if args.max_frames is None else min(source.count or args.max_frames, args.max_frames)
    bar = tqdm(total=total, desc="video", unit="frame", disable=args.no_progress)
    encoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="safeland-video-encode")
    reader = _ReadAhead(source.frames())
    encoding, signum, t0 = None, None, time.perf_counter()

    def encode(rgb, res) -> None:
        rec.write_frame(cv2.cvtColor(annotate(rgb, res), cv2.COLOR_RGB2BGR))

    try:
        frames = iter(reader) if args.max_frames is None else itertools.islice(reader, args.max_frames)
        for rgb, res in vs.run(frames):  # the next frame's detection overlaps this one's later stages
            with stop.deferred():  # a signal waits until this frame is in every output
                record = frame_record(res, source=str(args.input))
                if camera is not None and res.site is not None:
                    record["mavlink"] = _send(args.mavlink, res, camera)
                if encoding is not None:
                    encoding.result()
                encoding = encoder.submit(encode, rgb, res)
                rec.add(record, mot_rows(res))
                bar.update(1)
    except KeyboardInterrupt as exc:  # _Stop, or Ctrl-C raised as Python's own KeyboardInterrupt
        signum = getattr(exc, "signum", signal.SIGINT)
    finally:
        stop.hold()  # from here on a signal waits: the outputs are finished, whole
        bar.close()
        reader.close()
        try:
            if encoding is not None:
                encoding.result()  # the last frame is in the MP4 before it is closed
        finally:
            encoder.shutdown(wait=True)
    return time.perf_counter() - t0, signum


class _ReadAhead:
    """The frames of an iterator, each next one read in a daemon thread while the caller works on the current one
    (a stalled live input never holds up the end of the run); an error reading a frame comes out where that
    frame would have."""

    _DONE = object()

    def __init__(self, frames):
        import queue
        import threading

        self._it, self._ask, self._got = iter(frames), queue.SimpleQueue(), queue.SimpleQueue()
        threading.Thread(target=self._work, name="safeland-video-read", daemon=True).start()
        self._ask.put(True)

    def _work(self) -> None:
        while self._ask.get():
            try:
                item = (next(self._it, self._DONE), None)
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                item = (None, exc)
            self._got.put(item)
            if item[1] is not None or item[0] is self._DONE:
                return
        close = getattr(self._it, "close", None)
        if close is not None:
            close()  # the input is released (a camera, a file)

    def __iter__(self):
        while True:
            frame, error = self._got.get()
            if error is not None:
                raise error
            if frame is self._DONE:
                return
            self._ask.put(True)
            yield frame

    def close(self) -> None:
        """Stop after the read in progress (if any) and release the input."""
        self._ask.put(False)


def _send(endpoint: str, res, camera) -> dict:
    """LANDING_TARGET for this frame's site (frame pixels of the full-size camera)."""
    from dataclasses import replace

    from safeland.landing.mavlink import send_landing_target

    s = res.site
    centre = tuple(float(v) for v in res.to_frame_px(s.center_px))
    site = replace(s, center_px=centre, radius_px=s.radius_px / res.map_scale, ellipse_center_px=centre)
    fields = send_landing_target(endpoint, site, camera)
    return {"endpoint": endpoint, "sent": True, "landing_target": {k: (round(v, 6) if isinstance(v, float) else v)
                                                                   for k, v in fields.items()}}
