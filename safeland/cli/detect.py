"""`safeland detect` (images or a video's frame folder -> boxes, overlays, COCO results, MOT det.txt) and
`safeland detect-eval` (COCO mAP of a detector against ground truth)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safeland.cli.numbers import COUNT, POSITIVE, THREADS, number
from safeland.errors import SafelandError


_SLICE_PX = number(64, 4096, integer=True)


def _slice_option(text: str):
    """`--slice`: "auto", "none" or a slice side in pixels."""
    return text if text == "auto" else None if text == "none" else _SLICE_PX(text)


def _add_detector_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default="default",
                   help="detector: 'default' (shipped), a checkpoint .pt, an exported .onnx, or yolo:PATH.pt "
                        "(your own ultralytics weights, extra 'yolo'; a pickle: only files you trust)")
    p.add_argument("--backend", choices=("torch", "onnx"), default="torch",
                   help="run a checkpoint with PyTorch or onnxruntime (extra 'onnx')")
    p.add_argument("--input-px", type=number(32, 8192, integer=True), default=None,
                   help="long side of the whole-frame pass (default: the model's, 640 for the shipped one)")
    p.add_argument("--slice", type=_slice_option, default="auto", metavar="PX|auto|none",
                   help="also detect on native-resolution slices of PX x PX (small objects); auto (default): slices "
                        "of the model's input size for frames longer than 3 input sizes (4K), chosen on validation; "
                        "none: whole frame only")
    p.add_argument("--gsd-m", type=POSITIVE, default=None, metavar="M",
                   help="the frames' ground resolution in metres per pixel: they are resampled to the detector's "
                        "working resolution and sliced at its input size (docs/ground_scale.md)")
    p.add_argument("--overlap", type=number(0, 0.9), default=0.2, help="share of a slice its neighbours overlap (default 0.2)")
    p.add_argument("--threads", type=THREADS, default=None,
                   help="CPU threads for inference (at most the CPUs this process may use: more are capped)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "detect", help="detect people and vehicles in aerial images or a video's frames",
        description="Boxes of people, two-wheelers, vehicles and large vehicles. Writes <stem>_dets.png overlays "
        "and detections.json (COCO results, with each image's file name); for a folder of video frames also "
        "det.txt (MOTChallenge detections, frames in name order) that `safeland track --dets` reads.")
    p.add_argument("images", nargs="+", help="image files, or one folder of a video's frames")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--conf", type=number(0, 1, lo_open=True), default=0.3, help="confidence threshold in (0, 1] (default 0.3)")
    p.add_argument("--overwrite", action="store_true", help="replace outputs of an earlier run")
    _add_detector_options(p)
    p.set_defaults(func=_detect)

    e = subparsers.add_parser(
        "detect-eval", help="COCO mAP@50, mAP@50:95, per-class AP@50 and recall of a detector",
        description="Scores a detector against COCO ground truth with pycocotools. Ground-truth classes map onto "
        "safeland's by the table of docs/detection.md; classes absent from the ground truth are left out of the mean.")
    e.add_argument("--coco", required=True, help="COCO instances JSON (ground truth)")
    e.add_argument("--images", default=None, help="folder of its images (default: images/ beside the JSON)")
    e.add_argument("--json", default=None, help="also write the scores to this JSON file")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    e.add_argument("--max-images", type=COUNT, default=None, help="evaluate only the first N images")
    _add_detector_options(e)
    e.set_defaults(func=_detect_eval)


def _check_common(args) -> None:
    from safeland.dynamic.detect.base import check_slicing

    if args.slice not in (None, "auto"):
        check_slicing(args.slice, args.overlap)
    if args.input_px is not None and not (32 <= args.input_px <= 8192):
        raise SafelandError(f"--input-px must be in [32, 8192] pixels, got {args.input_px}")
    if args.threads is not None and args.threads < 1:
        raise SafelandError(f"--threads must be at least 1, got {args.threads}")


def _load(args, conf: float):
    from safeland.dynamic.detect import Detector

    return Detector.load(args.model, backend=args.backend, threads=args.threads, input_px=args.input_px, conf=conf)


def _inputs(images: list[str]) -> tuple[list[tuple[int, Path]], bool]:
    """(frame number, path) pairs and whether the input is one folder of video frames."""
    from safeland.io import numbered_images

    if len(images) == 1 and Path(images[0]).is_dir():
        return numbered_images(images[0], option="IMAGES"), True
    return [(i + 1, Path(p)) for i, p in enumerate(images)], False


def _refuse_out_among_inputs(out: Path, frames: list[tuple[int, Path]], is_video: bool, given: str) -> None:
    """An --out that is the input folder (or inside it), or the folder of an input photo, would have the overlays
    read back as frames or photos by the next run over that folder."""
    dest = out.resolve()
    if is_video:
        folder = Path(given).resolve()
        if dest == folder or folder in dest.parents:
            raise SafelandError(f"--out {out}: is the input folder {given} or inside it, so the overlays would be "
                                "read back as frames; choose an --out outside the input folder")
        return
    inside = next((p for _, p in frames if p.resolve().parent == dest), None)
    if inside is not None:
        raise SafelandError(f"--out {out}: is the folder of the input {inside}, so the overlays would join the "
                            "input photos; choose another --out")


def _detect(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from safeland import viz
    from safeland.dynamic.detect.base import check_conf
    from safeland.dynamic.detect.evaluate import detections_to_coco
    from safeland.io import atomic_path, check_images, check_out_dir, ensure_out_dir, read_image, refuse_existing, \
        write_json, write_png
    from safeland.dynamic.track import write_mot

    check_conf(args.conf)
    _check_common(args)
    out = check_out_dir(args.out)
    frames, is_video = _inputs(args.images)
    _refuse_out_among_inputs(out, frames, is_video, args.images[0])
    # every input is decoded (a truncated body shows only then) before the model loads or anything is written
    check_images([p for _, p in frames], decode=True, min_px=8)
    stems = [p.stem for _, p in frames]
    dup = {s for s in stems if stems.count(s) > 1}
    if dup:
        raise SafelandError(f"several images share the name {sorted(dup)[0]!r}; their overlays would collide "
                            "(rename them or run them separately)")
    written = [out / f"{s}_dets.png" for s in stems] + [out / "detections.json"] + ([out / "det.txt"] if is_video else [])
    if not args.overwrite:
        refuse_existing(written, out)
    detector = _load(args, args.conf)
    out = ensure_out_dir(out)
    results, mot = [], []
    counts = np.zeros(len(detector.classes), np.int64)
    for image_id, (frame, path) in enumerate(tqdm(frames, desc="detect", unit="img", disable=args.no_progress), 1):
        rgb = read_image(path)
        det = detector.detect(rgb, slice_px=args.slice, overlap=args.overlap, gsd_m=args.gsd_m)
        write_png(out / f"{path.stem}_dets.png", viz.draw_detections(rgb, det))
        results.extend(detections_to_coco(det, image_id, path.name))
        counts += np.bincount(det.class_id, minlength=len(counts))[:len(counts)] if len(det) else 0
        for box, score in zip(det.xyxy, det.confidence):
            mot.append((frame, box[0], box[1], box[2] - box[0], box[3] - box[1], score))
    write_json(out / "detections.json", results)
    if is_video:
        if mot:
            a = np.asarray(mot, np.float64)
            write_mot(out / "det.txt", a[:, 0].astype(np.int64), -np.ones(len(a), np.int64), a[:, 1:5], a[:, 5])
        else:
            with atomic_path(out / "det.txt") as tmp:
                tmp.write_text("", encoding="utf-8")
    summary = ", ".join(f"{int(n)} {name}" for name, n in zip(detector.classes, counts) if n) or "no objects"
    print(f"{len(frames)} image(s): {summary} -> {out}/" +
          (f" (det.txt for safeland track --dets {out}/det.txt --start-score {detector.conf:g})" if is_video else ""))
    return 0


def _detect_eval(args: argparse.Namespace) -> int:
    from safeland.dynamic.detect.evaluate import EVAL_CONF, evaluate_detector
    from safeland.io import check_images, refuse_existing_files, write_json
    from safeland.training.datasets.detection import fit_to_image, read_coco

    _check_common(args)
    if args.max_images is not None and args.max_images < 1:
        raise SafelandError(f"--max-images must be at least 1, got {args.max_images}")
    if not args.overwrite:
        refuse_existing_files(args.json)
    try:
        samples = read_coco(args.coco, args.images)
    except SafelandError as exc:  # the reader names the file as given; say which option gave it
        if str(exc).startswith(f"{args.coco}:"):
            raise SafelandError(f"--coco {exc}") from None
        raise
    samples = samples[:args.max_images] if args.max_images else samples
    missing = next((s.image_path for s in samples if not s.image_path.is_file()), None)
    if missing is not None:
        raise SafelandError(f"--coco {args.coco}: its image {missing} does not exist; pass --images DIR")
    paths = {str(s.image_path) for s in samples}

    def its_image(exc: SafelandError) -> SafelandError:  # "images/a.png: ..." would read "--images/a.png: ..."
        return SafelandError(f"--coco {args.coco}: its image {exc}") if str(exc).split(": ", 1)[0] in paths else exc

    try:  # every image is readable (headers) before the model loads; the sizes bound boxes the file gives none for
        for s, (w, h) in zip(samples, check_images([s.image_path for s in samples])):
            if s.width is None or s.height is None:
                fit_to_image(s, w, h)
    except SafelandError as exc:
        raise its_image(exc) from None
    clipped = sum(s.clipped for s in samples)
    if clipped:
        print(f"safeland detect-eval: {clipped} ground-truth box(es) reached past their image and were clipped to "
              "it", file=sys.stderr)
    detector = _load(args, EVAL_CONF)
    try:
        m = evaluate_detector(detector, samples, slice_px=args.slice, overlap=args.overlap,
                              max_images=args.max_images, progress=not args.no_progress, gsd_m=args.gsd_m)
    except SafelandError as exc:
        raise its_image(exc) from None
    print(f"{'class':>14} {'boxes':>6} {'AP@50':>7} {'AP@50:95':>9} {'recall@50':>10}")
    for name, c in m["per_class"].items():
        print(f"{name:>14} {c['n_boxes']:6d} {c['ap50']:7.3f} {c['ap50_95']:9.3f} {c['recall50']:10.3f}")
    print(f"{'all':>14} {m['n_boxes']:6d} {m['map50']:7.3f} {m['map50_95']:9.3f}")
    sizes = ", ".join(f"{k} {v:.3f}" for k, v in m["ap50_by_size"].items() if v == v)
    print(f"({m['n_images']} images; AP@50 by size: {sizes or 'n/a'}; {m['ms_per_image']} ms per image"
          f"{', slices ' + str(args.slice) if args.slice else ', whole frame'}"
          f"{f', ground {args.gsd_m:g} m/px' if args.gsd_m else ''})")
    if args.json:
        per_class = m["per_class"]
        write_json(args.json, {"model": str(args.model), "coco": str(args.coco), "slice_px": args.slice,
                               "overlap": args.overlap if args.slice else None, **_ground_record(args), **m,
                               "ap50": {k: v["ap50"] for k, v in per_class.items()},
                               "recall50": {k: v["recall50"] for k, v in per_class.items()}})
        print(f"wrote {args.json}")
    return 0


def _ground_record(args) -> dict:
    """What every JSON output says of the frames' ground resolution (docs/ground_scale.md)."""
    return {"gsd_m": args.gsd_m, "gsd_source": "unknown" if args.gsd_m is None else "given"}
