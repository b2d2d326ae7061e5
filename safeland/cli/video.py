"""`safeland video INPUT --out DIR`: dynamic safety maps and a stable landing site over a drone's video.

INPUT is a video file, a folder of frames, a camera index or a stream URL. Every frame goes through
`safeland.dynamic.video.VideoSafety` (detection, ego-motion, tracking, forecasting, static and dynamic maps, site with
hysteresis). Writes DIR/video.mp4 (annotated), DIR/frames.jsonl (one record per frame, schema
safeland/schemas/video-frames-v1.json), DIR/tracks.txt (MOTChallenge) and DIR/report.md with report.png.
"""

from __future__ import annotations

import argparse
import sys

from safeland.cli.numbers import COUNT, FRACTION, number

OUTPUTS = ("video.mp4", "frames.jsonl", "tracks.txt", "report.md", "report.png")


def register(subparsers) -> None:
    from safeland.cli.sites import add_site_arguments

    p = subparsers.add_parser(
        "video", help="dynamic safety maps and a stable landing site over a drone video (file, frames, camera)",
        description="Runs detection, ego-motion, tracking, forecasting, the static and dynamic safety maps and "
                    "landing-site selection with hysteresis on every frame of INPUT (a video file, a folder of "
                    "frames, a camera index or a stream URL; Ctrl-C ends a live input cleanly). Writes "
                    f"{', '.join(OUTPUTS)} into --out. Nadir views: the ground scale comes from --gsd-m, or "
                    "--altitude-m with --fov-deg.")
    p.add_argument("input", metavar="INPUT", help="video file, folder of frames, camera index (0) or stream URL")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--fps", type=number(0, 1000, lo_open=True, hi_open=True), default=None,
                   help="frames per second of INPUT (default: the video's own; needed for a folder of frames)")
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
    p.add_argument("--threads", type=COUNT, default=None, help="threads of the models")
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


def handler(args: argparse.Namespace) -> int:
    import itertools
    import json
    import time

    import cv2
    import numpy as np
    from tqdm import tqdm

    from safeland.cli.dynamic import _ground_scale
    from safeland.cli.sites import camera_from_args, check_site_arguments, parse_zooms
    from safeland.errors import SafelandError
    from safeland.io import check_out_dir, ensure_out_dir, refuse_existing
    from safeland.dynamic.track import write_mot
    from safeland.dynamic.video import VideoSafety
    from safeland.dynamic.video.outputs import frame_record, mot_rows, summary, write_report
    from safeland.dynamic.video.sources import open_video

    out = check_out_dir(args.out)
    if not args.overwrite:
        refuse_existing([out / n for n in OUTPUTS], out)
    for name, v in (("--static-every", args.static_every), ("--max-frames", args.max_frames or 1)):
        if v < 1:
            raise SafelandError(f"{name} must be >= 1, got {v}")
    if args.fps is not None and not (0 < args.fps < 1000):
        raise SafelandError(f"--fps must be a positive number of frames per second, got {args.fps}")
    source = open_video(args.input)
    fps = args.fps or source.fps
    if fps is None:
        raise SafelandError(f"INPUT {args.input}: its frame rate is unknown ({source.kind}); pass --fps")
    width, height = source.size
    gsd = _ground_scale(args, width, height)
    check_site_arguments(args, width, height)
    camera = camera_from_args(args, width, height) if args.mavlink else None
    from safeland.dynamic.forecast.classes import parse_class_forecasters

    by_class = parse_class_forecasters(args.class_forecaster, what="--class-forecaster")
    if by_class and args.forecaster != "seq2seq":
        raise SafelandError("--class-forecaster goes with --forecaster seq2seq")
    vs = VideoSafety(gsd_m=gsd, fps=fps, detector=args.detector, predictor=args.model, backend=args.backend,
                     forecaster=args.forecaster, class_forecasters=by_class or None, tracker=args.tracker,
                     static_every=args.static_every, detect_every=args.detect_every,
                     smoothing=args.smoothing, hysteresis=not args.no_hysteresis, landing=_landing(args),
                     map_px=args.map_px, det_conf=args.det_conf, slice_px=args.slice_px,
                     zooms=parse_zooms(args.zooms), threads=args.threads)
    out = ensure_out_dir(out)
    writer = cv2.VideoWriter(str(out / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
    if not writer.isOpened():
        raise SafelandError(f"--out {out}: cannot write video.mp4 (OpenCV has no MP4 encoder here)")
    records, rows, interrupted = [], [], False
    total = source.count if args.max_frames is None else min(source.count or args.max_frames, args.max_frames)
    bar = tqdm(total=total, desc="video", unit="frame", disable=args.no_progress)
    t0 = time.perf_counter()
    # Reading (decoding) the next frame and annotating and encoding the last one run in threads beside the chain
    # (OpenCV releases the GIL); one frame each way in flight, so the outputs stay in order and whole.
    from concurrent.futures import ThreadPoolExecutor

    io_threads = ThreadPoolExecutor(max_workers=2, thread_name_prefix="safeland-video-io")
    encoding = None

    def encode(rgb, res) -> None:
        writer.write(cv2.cvtColor(annotate(rgb, res), cv2.COLOR_RGB2BGR))

    try:
        with open(out / "frames.jsonl", "w", encoding="utf-8") as jsonl:
            frames = _read_ahead(source.frames(), io_threads)
            if args.max_frames is not None:
                frames = itertools.islice(frames, args.max_frames)
            for rgb, res in vs.run(frames):  # the next frame's detection overlaps this one's later stages
                rec = frame_record(res, source=str(args.input))
                if camera is not None and res.site is not None:
                    rec["mavlink"] = _send(args.mavlink, res, camera)
                jsonl.write(json.dumps(rec) + "\n")  # whole lines only: the file stays valid if the run stops
                jsonl.flush()
                if encoding is not None:
                    encoding.result()
                encoding = io_threads.submit(encode, rgb, res)
                records.append(rec)
                rows += mot_rows(res)
                bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        try:
            if encoding is not None:
                encoding.result()  # the last frame is in the MP4 before it is closed
        finally:
            io_threads.shutdown(wait=True, cancel_futures=True)
            writer.release()
        wall = time.perf_counter() - t0
        r = np.array([row[:7] for row in rows], np.float64).reshape(-1, 7)
        write_mot(out / "tracks.txt", r[:, 0], r[:, 1], r[:, 2:6], r[:, 6])
        if records:
            write_report(out, records, fps, wall, str(args.input), interrupted=interrupted)
    s = summary(records, fps, wall)
    print(f"wrote {len(records)} frame(s) to {out}{' (interrupted)' if interrupted else ''}: a site at "
          f"{100 * s['availability']:.1f} % of frames, {s['site_switches']} switch(es), "
          f"{s['fps_end_to_end'] or 0:.2f} frames/s end to end ({gsd:.4f} m/px, {vs.ego.resets} ego-motion reset(s))")
    if not records:
        print("safeland video: no frame was processed", file=sys.stderr)
    return 0


def _read_ahead(frames, pool):
    """The frames of an iterator, each next one read in `pool` while the caller works on the current one; an
    error reading a frame comes out where that frame would have."""
    done = object()
    it = iter(frames)
    ahead = pool.submit(next, it, done)
    while True:
        frame = ahead.result()
        if frame is done:
            return
        ahead = pool.submit(next, it, done)
        yield frame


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
