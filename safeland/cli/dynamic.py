"""`safeland dynamic`: dynamic safety maps (and landing sites) over a video's frames, from its tracks.

Reads a tracker's MOTChallenge result (`safeland track` writes one) and the frames, and feeds each sampled frame
with its tracks to `safeland.dynamic.video.VideoSafety` (the chain of `safeland video` without its detector and tracker):
ego-motion between the samples (unless `--static-camera`), forecasts of every track, and every `--every` samples
the dynamic map of the model's static map of that frame, written out; with `--sites` also the landing sites
chosen on it (the `map --sites` options and outputs).
"""

from __future__ import annotations

import argparse

from safeland.cli import add_no_progress_argument
from safeland.cli.numbers import COUNT, NON_NEGATIVE, POSITIVE, THREADS

SUFFIXES = ("_dynamic_ranks.png", "_dynamic_overlay.png", "_dynamic.npz")


def register(subparsers) -> None:
    from safeland.cli.model import add_rank_threshold_argument
    from safeland.cli.sites import add_site_arguments

    p = subparsers.add_parser(
        "dynamic", help="dynamic safety maps (forecast corridors) and landing sites over a video's frames",
        description="For every --every-th sampled frame write <frame>_dynamic_ranks.png, <frame>_dynamic_overlay.png "
                    "(forecast paths drawn) and <frame>_dynamic.npz (ranks, score, confidence, track ids, forecasts); "
                    "with --sites also <frame>_sites.json / _sites.png. Nadir views: the ground scale comes from "
                    "--gsd-m, or --altitude-m with --fov-deg.")
    p.add_argument("--tracks", required=True, help="tracker result, MOTChallenge format (safeland track --out)")
    p.add_argument("--images", required=True, help="the video's frame folder (frame numbers in the names)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--frame-step", type=COUNT, default=1,
                   help="video frames per forecaster sample; the forecaster expects 2.5 samples/s (12 at 30 fps)")
    p.add_argument("--every", type=COUNT, default=1, help="write a map every N samples (default 1)")
    p.add_argument("--model", default="default", help="static safety model: default, a checkpoint, an exported "
                                                      ".onnx, or 'none' (all ground safe: only the agents decide)")
    p.add_argument("--backend", default="torch", choices=("torch", "onnx"), help="static model runtime")
    add_rank_threshold_argument(p)
    p.add_argument("--forecaster", default="seq2seq", choices=("seq2seq", "current"),
                   help="seq2seq: the shipped forecaster by class with its scene memory; current: agents where they "
                        "stand")
    p.add_argument("--agent-class", default="person", choices=("person", "two_wheeler", "vehicle", "large_vehicle"),
                   help="the detector class of the file's tracks (MOT files carry none): picks their forecaster "
                        "(default person)")
    p.add_argument("--class-forecaster", action="append", default=[], metavar="CLASS=CHECKPOINT",
                   help="forecast agents of this detector class with this forecaster checkpoint ('default' = the "
                        "default network); repeatable")
    p.add_argument("--radius-m", type=NON_NEGATIVE, default=0.5, help="agents' body radius, metres (default 0.5)")
    p.add_argument("--z", type=POSITIVE, default=2.0, help="corridor half-width in forecast sigmas (default 2)")
    p.add_argument("--falloff-m", type=NON_NEGATIVE, default=None, help="moderately-safe band outside the corridors, m")
    p.add_argument("--static-camera", action="store_true", help="the camera does not move: no ego-motion")
    p.add_argument("--threads", type=THREADS, default=None, help="torch threads for the static model")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    add_no_progress_argument(p)
    add_site_arguments(p)
    p.set_defaults(func=handler)


def _ground_scale(args, width_px: int, height_px: int) -> float:
    """Metres per pixel of the nadir frames, from --gsd-m or --altitude-m with --fov-deg."""
    from safeland.cli.sites import camera_from_args
    from safeland.errors import SafelandError

    if float(args.pitch_deg or 0.0) != 0.0:
        raise SafelandError("safeland dynamic works on nadir views; --pitch-deg must be 0")
    if args.gsd_m is not None:
        camera_from_args(args, width_px, height_px)  # the same checks as map --sites
        if not args.gsd_m > 0:
            raise SafelandError(f"--gsd-m must be a positive number of metres, got {args.gsd_m}")
        return float(args.gsd_m)
    camera = camera_from_args(args, width_px, height_px)
    if camera is None or camera.altitude_m is None:
        raise SafelandError("safeland dynamic needs the ground scale: pass --gsd-m, or --altitude-m with --fov-deg")
    return float(camera.altitude_m / camera.fx_px)


def handler(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from safeland import viz
    from safeland.cli.sites import check_site_arguments, handle_sites, parse_zooms
    from safeland.errors import SafelandError
    from safeland.io import (check_images, check_out_dir, ensure_out_dir, numbered_images, read_image,
                             refuse_existing, write_npz, write_png)
    from safeland.dynamic.track import Tracks, read_mot

    out = check_out_dir(args.out)
    if args.frame_step < 1 or args.every < 1:
        raise SafelandError(f"--frame-step and --every must be >= 1, got {args.frame_step} and {args.every}")
    tracks = read_mot(args.tracks, kind="res")
    if len(tracks) and (tracks.ids < 1).any():
        raise SafelandError(f"--tracks {args.tracks}: has rows without a track id (-1); pass a tracker's result "
                            "(safeland track --out), not detections")
    images = numbered_images(args.images)
    first = images[0][0]
    sampled = [(f, p) for f, p in images if (f - first) % args.frame_step == 0]
    decisions = {f for k, (f, _) in enumerate(sampled) if k % args.every == 0}
    if not set(tracks.frame.tolist()) & {f for f, _ in sampled}:
        raise SafelandError(f"--tracks {args.tracks}: no track belongs to a sampled frame of --images {args.images}; "
                            "are they the same sequence (and is --frame-step right)?")
    # every frame is readable and of one size before anything is written
    sizes = check_images([p for _, p in sampled])
    width, height = sizes[0]
    for (_, p), size in zip(sampled, sizes):
        if size != (width, height):
            raise SafelandError(f"--images: {p.name} is {size[0]}x{size[1]} but the first frame is "
                                f"{width}x{height}; all frames must have one size")
    gsd_m = _ground_scale(args, width, height)
    names = [f"{f:06d}" for f in sorted(decisions)]
    suffixes = SUFFIXES + (("_sites.json", "_sites.png") if args.sites else ())
    if not args.overwrite:
        refuse_existing([out / f"{n}{s}" for n in names for s in suffixes], out)
    if args.sites:
        check_site_arguments(args, width, height)
    if getattr(args, "max_disagreement", None) is not None:
        raise SafelandError("--max-disagreement (the refusal on unfamiliar ground) is not available in "
                            "safeland dynamic yet; use it with safeland map --sites")
    predictor = None
    if args.model != "none":
        from safeland.static.predictor import Predictor

        predictor = Predictor.load(args.model, backend=args.backend, threads=args.threads,
                                   rank_threshold=args.rank_threshold)
        if predictor.input_mode != "rgb" or predictor.levels != 5:
            raise SafelandError(f"--model {args.model}: safeland dynamic needs an RGB model with 5 ranks (OR-SLZNet "
                                f"or SEG-SLZNet), got a {predictor.input_mode}-mode model with {predictor.levels} levels")
    # The chain of safeland video, fed the tracks of the file at the forecaster's sample rate: one call per
    # sample, the static map made at the written samples (no smoothing), full-resolution maps, sites chosen here.
    from safeland.dynamic.video import FORECAST_FPS, VideoSafety

    from safeland.dynamic.detect import CLASSES
    from safeland.dynamic.forecast.classes import parse_class_forecasters

    by_class = parse_class_forecasters(args.class_forecaster, what="--class-forecaster")
    if by_class and args.forecaster != "seq2seq":
        raise SafelandError("--class-forecaster goes with --forecaster seq2seq")
    agent_class = CLASSES.index(args.agent_class)
    vs = VideoSafety(gsd_m=gsd_m, fps=FORECAST_FPS, detector=None, predictor=predictor,
                     forecaster=args.forecaster, class_forecasters=by_class or None, static_every=args.every,
                     smoothing=0.0, map_px=max(width, height), radius_m={"person": args.radius_m}, z=args.z,
                     falloff_m=args.falloff_m, zooms=parse_zooms(args.zooms) if args.sites else (1.0,),
                     choose_site=False, static_camera=args.static_camera)
    out = ensure_out_dir(out)
    written = 0
    for f, path in tqdm(sampled, desc="dynamic", unit="frame", disable=args.no_progress):
        rgb = read_image(path)
        rows = tracks.rows(f)
        boxes = tracks.boxes_xyxy[rows]
        n = len(boxes)
        res = vs.update(rgb, tracks=Tracks(boxes, tracks.ids[rows].astype(np.int64), np.ones(n),
                                           np.full(n, agent_class, np.int64), np.arange(n)),
                        refresh_static=f in decisions)
        if f not in decisions:
            continue
        fc = res.forecasts
        name = f"{f:06d}"
        write_png(out / f"{name}_dynamic_ranks.png", viz.rank_palette(res.map.ranks))
        picture = viz.overlay(rgb, viz.rank_palette(res.map.ranks), alpha=0.45)
        write_png(out / f"{name}_dynamic_overlay.png", viz.draw_forecasts(picture, fc.positions_px, fc.mean_px))
        write_npz(out / f"{name}_dynamic.npz", ranks=res.map.ranks, score=res.map.score,
                  confidence=res.map.confidence, track_ids=fc.ids, centres_px=fc.positions_px,
                  forecast_px=fc.mean_px, forecast_sigma_px=fc.sigma_px)
        if args.sites:
            handle_sites(args, rgb, res.map, out, name)
        written += 1
    ego = vs.ego
    print(f"wrote {written} dynamic map(s) for {len(sampled)} sampled frame(s) to {out} "
          f"({gsd_m:.4f} m/px, {'no ego-motion' if ego is None else f'{ego.resets} ego-motion reset(s)'})")
    return 0
