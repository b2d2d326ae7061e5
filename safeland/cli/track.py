"""`safeland track` (detections -> tracks, MOTChallenge files) and `safeland track-eval` (HOTA, MOTA, IDF1)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from safeland.cli import add_no_progress_argument
from safeland.cli.numbers import COUNT, FINITE, NON_NEGATIVE_INT, POSITIVE, number


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "track",
        help="track detections (MOTChallenge det.txt) into a MOTChallenge result file",
        description="Multi-object tracking with the 'trackers' package (SORT, ByteTrack, OC-SORT, BoT-SORT). "
        "Reads frame,id,left,top,width,height,conf,... detections and writes frame,id,left,top,width,height,"
        "conf,-1,-1,-1 tracks. With --images and --cmc the camera motion between frames is estimated by "
        "safeland.dynamic.egomotion and compensated in the trackers' predictions.",
    )
    p.add_argument("--dets", required=True, help="MOTChallenge detection file (det.txt)")
    p.add_argument("--out", required=True, help="result file to write (MOTChallenge format)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--tracker", default="bytetrack", help="sort, bytetrack, ocsort or botsort (default bytetrack)")
    p.add_argument("--images", default=None,
                   help="folder of the sequence's frames (e.g. img1/): gives the frame list; needed for --cmc")
    p.add_argument("--min-score", type=FINITE, default=0.0, help="drop detections with a lower score (default 0)")
    p.add_argument("--cmc", action="store_true",
                   help="camera-motion compensation from safeland.dynamic.egomotion homographies (needs --images)")
    p.add_argument("--cmc-method", default=None, help="safeland.dynamic.egomotion method (default: its own default)")
    p.add_argument("--frame-rate", type=POSITIVE, default=30.0,
                   help="video frame rate; the trackers' lost-track buffers are in 30 fps frames (default 30)")
    p.add_argument("--lost-track-buffer", type=NON_NEGATIVE_INT, default=None,
                   help="frames (at 30 fps) a lost track is kept")
    p.add_argument("--min-hits", type=COUNT, default=None,
                   help="consecutive matched frames before a track gets an id (trackers' minimum_consecutive_frames)")
    p.add_argument("--iou", type=number(0, 1, lo_open=True), default=None,
                   help="association IoU threshold (minimum_iou_threshold; BoT-SORT: first association)")
    p.add_argument("--start-score", type=number(0, 1), default=None, metavar="S",
                   help="score from which a detection may start a track, and the split into the first and second "
                        "association (the trackers' track_activation_threshold and high_conf_det_threshold; default "
                        "the tracker's own, 0.7 for ByteTrack). For det.txt of safeland detect pass the detector's "
                        "threshold (0.3 for the shipped one): with 0.7 its detections start no track")
    p.add_argument("--box-source", choices=("detection", "state"), default="detection",
                   help="write the matched detection's box (default) or the Kalman state after the update")
    add_no_progress_argument(p)
    p.set_defaults(func=_track)

    e = subparsers.add_parser(
        "track-eval",
        help="score a tracking result against ground truth: HOTA, MOTA, IDF1",
        description="HOTA (alpha 0.05..0.95), CLEAR MOT (MOTA, MOTP, FP, FN, ID switches) and Identity (IDF1) "
        "metrics, computed as TrackEval does for MOTChallenge (MOT15 gt: every row with flag != 0 counts; "
        "MOT16+ gt: pedestrians only, distractor matches removed).",
    )
    e.add_argument("--gt", required=True, help="ground truth gt.txt")
    e.add_argument("--res", required=True, help="tracker result file")
    e.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    e.add_argument("--iou", type=number(0, 1, lo_open=True), default=0.5,
                   help="IoU for a match in MOTA/IDF1 (default 0.5)")
    e.add_argument("--gt-format", choices=("auto", "mot15", "mot16"), default="auto",
                   help="gt column layout (auto: 9 values per line = MOT16+, else MOT15)")
    e.set_defaults(func=_track_eval)


def _cmc_homographies(images: list[tuple[int, Path]], dets, method: str | None, progress: bool) -> dict:
    """Frame -> homography from the previous image to this one, where the ego-motion is reliable; the
    detections of each frame are masked out of the estimate."""
    from tqdm import tqdm

    from safeland.dynamic.egomotion import DEFAULT_METHOD, sequence_motion
    from safeland.errors import SafelandError
    from safeland.io import check_images, read_image

    sizes = check_images([p for _, p in images])  # one size for all, checked before the long loop
    for (_, path), size in zip(images, sizes):
        if size != sizes[0]:
            raise SafelandError(f"--images: {path.name} is {size[0]}x{size[1]} but the first frame is "
                                f"{sizes[0][0]}x{sizes[0][1]}; all frames must have one size")
    motions = sequence_motion((read_image(p) for _, p in images),
                              (dets.boxes_xyxy[dets.rows(f)] for f, _ in images), method=method or DEFAULT_METHOD)
    motions = tqdm(motions, total=len(images), desc="ego-motion", unit="frame", disable=not progress)
    out = {f: m.H_prev_to_cur for (f, _), m in zip(images, motions) if m.reliable}
    unreliable = max(len(images) - 1, 0) - len(out)
    if unreliable:
        print(f"safeland track: {unreliable} frame pair(s) had no reliable ego-motion; tracked without CMC there",
              file=sys.stderr)
    return out


def _under_option(flag: str, given: str, call, *args, **kwargs):
    """`call(*args, **kwargs)`, its errors about the file (or a file in the folder) `given` said to come from
    `flag`: a message that opens with `dets/d.txt:3` would otherwise have `dets` taken for the option
    (`cli.in_flags`) and read `--dets/d.txt:3`."""
    from safeland.errors import SafelandError

    try:
        return call(*args, **kwargs)
    except SafelandError as exc:
        if str(exc).startswith((given, str(Path(given)))):
            raise SafelandError(f"{flag} {exc}") from None
        raise


def _track(args: argparse.Namespace) -> int:
    import numpy as np

    from safeland.errors import SafelandError
    from safeland.io import numbered_images, refuse_existing_files
    from safeland.dynamic.track import TRACKERS, read_mot, run_tracker_on_mot, write_mot

    refuse_existing_files(args.out, overwrite=args.overwrite)
    if args.tracker.lower() not in TRACKERS:
        raise SafelandError(f"--tracker {args.tracker!r} is unknown; choose one of {', '.join(sorted(TRACKERS))}")
    if args.cmc and not args.images:
        raise SafelandError("--cmc needs --images DIR (the frames the camera motion is estimated from)")
    if not (args.frame_rate > 0):
        raise SafelandError(f"--frame-rate must be positive, got {args.frame_rate}")
    dets = _under_option("--dets", args.dets, read_mot, args.dets, kind="det")
    kw: dict = {"frame_rate": args.frame_rate}
    if args.lost_track_buffer is not None:
        kw["lost_track_buffer"] = args.lost_track_buffer
    if args.min_hits is not None:
        kw["minimum_consecutive_frames"] = args.min_hits
    if args.iou is not None:
        key = "minimum_iou_threshold_first_assoc" if args.tracker.lower() == "botsort" else "minimum_iou_threshold"
        kw[key] = args.iou
    if args.start_score is not None:
        from safeland.dynamic.track.registry import detector_thresholds

        kw.update(detector_thresholds(args.tracker, args.start_score))
    frames = None
    homs = None
    if args.images:
        images = numbered_images(args.images)
        frames = [f for f, _ in images]
        beyond = int((~np.isin(dets.frame, frames)).sum())
        if beyond == len(dets):
            raise SafelandError(f"--dets {args.dets}: no detection belongs to a frame of --images {args.images}; "
                                "are they the same sequence?")
        if beyond:
            print(f"safeland track: {beyond} detection rows are for frames without an image and were ignored",
                  file=sys.stderr)
        if args.cmc:
            homs = _under_option("--images", args.images, _cmc_homographies, images, dets, args.cmc_method,
                                 not args.no_progress)
    import supervision  # noqa: F401  (imported before timing so ms/frame measures tracking only)
    import trackers  # noqa: F401

    t0 = time.perf_counter()
    res = run_tracker_on_mot(dets, args.tracker, min_score=args.min_score, frames=frames, homographies=homs,
                             progress=not args.no_progress, box_source=args.box_source, **kw)
    dt = time.perf_counter() - t0
    n_frames = len(frames) if frames is not None else int(dets.frame.max())
    write_mot(args.out, res.frame, res.ids, res.boxes_xywh, res.conf)
    print(f"wrote {args.out}: {len(res)} boxes, {len(np.unique(res.ids))} tracks over {n_frames} frames "
          f"({args.tracker}{', CMC' if homs is not None else ''}; {1000 * dt / max(n_frames, 1):.2f} ms/frame tracking)")
    return 0


def _track_eval(args: argparse.Namespace) -> int:
    from safeland.io import refuse_existing_files, write_json
    from safeland.dynamic.track import evaluate_mot_files

    refuse_existing_files(args.json, overwrite=args.overwrite)
    m = evaluate_mot_files(args.gt, args.res, iou_threshold=args.iou, gt_format=args.gt_format)
    if m["num_tracker_dets"] == 0:
        print(f"safeland track-eval: {args.res} has no tracks; scored as an empty result", file=sys.stderr)
    pct = ("HOTA", "DetA", "AssA", "MOTA", "MOTP", "IDF1", "recall", "precision")
    cnt = ("FP", "FN", "IDSW", "MT", "ML")
    print("  ".join(f"{k:>9}" for k in pct + cnt))
    print("  ".join(f"{100 * m[k]:9.2f}" for k in pct) + "  " + "  ".join(f"{m[k]:9d}" for k in cnt))
    print(f"({m['num_frames']} frames, {m['num_gt_dets']} gt boxes of {m['num_gt_ids']} objects, "
          f"{m['num_tracker_dets']} result boxes of {m['num_tracker_ids']} tracks; {m['gt_format']}; "
          f"MOTA/IDF1 at IoU {args.iou})")
    if args.json:
        write_json(args.json, {"gt": str(args.gt), "res": str(args.res), **m})
        print(f"wrote {args.json}")
    return 0
