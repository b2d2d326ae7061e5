"""`safeland train | evaluate | map | export`: the model commands (thin wrappers over the library).

`train` runs any config (its `task`: safety, detect or forecast); `evaluate` scores a safety model on a labelled
image dataset, or a trajectory forecaster on ETH/UCY, SDD or MOT tracks (chosen by `--dataset`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from safeland.errors import SafelandError
from safeland.cli.numbers import COUNT, FRACTION, NON_NEGATIVE_INT, POSITIVE, PROBABILITY, SEED, THREADS, \
    WRITERS, number
from safeland.io import PICTURE_FORMATS
from safeland.static.mapping import DEFAULT_SAVE, LARGE_PHOTO_PX, OUTPUTS, PICTURE_FORMAT, WINDOW_PX

DEPTH_EXTS = (".npy", ".npz", ".png", ".exr", ".tif", ".tiff")


def add_rank_threshold_argument(p: argparse.ArgumentParser) -> None:
    """`--rank-threshold P` for the commands that decode an ordinal model (map, evaluate, export, ...)."""
    p.add_argument("--rank-threshold", type=PROBABILITY, default=None, metavar="P",
                   help="ordinal models: rank >= k only where P(Y >= k) exceeds this (default: the model's own, "
                        "0.5); 0.75 = cost-sensitive for the asymmetric cost: fewer optimistic errors")


def _register_forecast_train(subparsers) -> None:
    """`forecast-train`: the older spelling of `train` for a forecaster config, with its shorthands."""
    from safeland.cli import add_no_progress_argument

    p = subparsers.add_parser("forecast-train", help="alias of `train` for a forecaster config (task: forecast)",
                              description="Train the seq2seq LSTM forecaster: the same as `safeland train CONFIG` "
                                          "with task: forecast (the default here), checkpoints every epoch into "
                                          "the config's out_dir; model.pt = best weights with sigma.")
    p.add_argument("config", help="YAML config, e.g. configs/forecast.yaml")
    p.add_argument("--resume", action="store_true", help="continue from <out_dir>/last.pt")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh in an out_dir that holds an earlier run (replaces its checkpoints)")
    p.add_argument("--out", dest="out_dir", help="run folder (overrides the config's out_dir)")
    # shorthands for --set train.<key>=VALUE
    p.add_argument("--epochs", type=COUNT, help="= --set train.epochs=N")
    p.add_argument("--max-minutes", type=POSITIVE, help="= --set train.max_minutes=M (stop at an epoch boundary)")
    p.add_argument("--loss", choices=["mse", "l2"], help="= --set train.loss=... (mse = thesis; l2 = mean distance)")
    p.add_argument("--seed", type=SEED, help="= --set train.seed=S (e.g. to train ensemble members)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set model.heading_frame=true (repeatable)")
    add_no_progress_argument(p)
    p.set_defaults(func=handle_forecast_train)


def register(subparsers) -> None:
    from safeland.cli import add_no_progress_argument

    p = subparsers.add_parser("train", help="train a model from a YAML config (task: safety, detect or forecast)",
                              description="Train the model a config describes; its `task` picks the stack: safety "
                                          "maps (docs/training.md; run under torchrun for multi-process "
                                          "data-parallel training), the detector (docs/detect.md) or the "
                                          "trajectory forecaster (docs/forecast.md).")
    p.add_argument("config", help="YAML config, e.g. configs/default.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set train.epochs=3 (repeatable)")
    p.add_argument("--out", dest="out_dir", default=None, help="run folder (overrides the config's out_dir)")
    p.add_argument("--out-dir", dest="out_dir", default=None, help=argparse.SUPPRESS)  # the old spelling
    p.add_argument("--resume", action="store_true", help="continue from <out_dir>/last.pt")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh in an out_dir that holds an earlier run (replaces its checkpoints)")
    add_no_progress_argument(p)
    p.set_defaults(func=handle_train)

    _register_forecast_train(subparsers)

    from safeland.cli.forecast import add_forecast_eval_arguments

    p = subparsers.add_parser("evaluate", help="evaluate a safety model or a trajectory forecaster on a dataset split",
                              description="A safety model on a labelled image dataset: pooled mIoU, Acc, Dice, MSE "
                                          "and AMSE per rank; JSON and a confusion PNG. A forecaster on trajectories "
                                          "(--dataset eth_ucy, sdd or mot): ADE/FDE (and calibration) as JSON.")
    p.add_argument("--model", default="default",
                   help="'default' (the shipped safety model, or forecaster for trajectory data), a checkpoint .pt or "
                        "an exported .onnx; for trajectories also cv (constant velocity) or seq2seq")
    p.add_argument("--dataset", required=True,
                   help="reader name: aeroscapes, semantic_drone, midair, uavid, valid, folder; or eth_ucy, sdd, mot")
    p.add_argument("--root", required=True, help="dataset folder (for mot: a MOT file or sequence folder)")
    p.add_argument("--split", default="test", help="train, val, test or all (default test)")
    p.add_argument("--scheme", default="sequence",
                   help="split scheme: sequence (default: whole sequences/flights per split), random, official, "
                        "or fold:F/N (cross-validation fold F of N over whole sequences/flights)")
    p.add_argument("--label-map", default=None, help="label map name or file (default: the dataset's Table 4.1 map)")
    p.add_argument("--haze", type=FRACTION, default=0.0, help="fraction of images to haze (needs depth), e.g. 0.25")
    p.add_argument("--margin-px", type=NON_NEGATIVE_INT, default=0, help="unsafe band around very unsafe GT pixels")
    p.add_argument("--ground-scale", type=POSITIVE, default=1.0, metavar="F",
                   help="evaluate at F x the photos' ground resolution (0.5 = as from twice the altitude): the "
                        "model sees each photo resized by F, its map is compared with the photo's own GT")
    p.add_argument("--backend", default="torch", choices=("torch", "onnx"))
    p.add_argument("--max-images", type=COUNT, default=None, help="evaluate only the first N images")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results as JSON")
    p.add_argument("--confusion", default=None, metavar="PNG",
                   help="confusion-matrix picture (default: beside --json as <name>_confusion.png)")
    p.add_argument("--threads", type=THREADS, default=None, help="inference threads")
    add_rank_threshold_argument(p)
    p.add_argument("--overwrite", action="store_true", help="replace existing --json / confusion files")
    p.add_argument("--per-class", action="store_true",
                   help="also AMSE and predicted ranks per source class of the label map (which surfaces err)")
    add_no_progress_argument(p)
    add_forecast_eval_arguments(p)
    p.set_defaults(func=handle_evaluate)

    p = subparsers.add_parser("map", help="safety maps for photos (ranks, overlay, npz, score, heat)",
                              description="Write, per image, the outputs named by --save (default "
                                          "<stem>_ranks.png, <stem>_overlay.jpg and <stem>.npz). Photos are "
                                          "decoded, mapped and written in parallel (docs/throughput.md).")
    p.add_argument("images", nargs="+", help="photos (any size), or folders of photos")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--model", default="default", help="'default', a checkpoint .pt or an exported .onnx")
    p.add_argument("--backend", default="auto", choices=("auto", "torch", "onnx"),
                   help="auto (default): onnxruntime when installed (the checkpoint's export is cached), else torch")
    p.add_argument("--save", default=",".join(DEFAULT_SAVE), metavar="NAME[,NAME...]",
                   help=f"outputs per image among {', '.join(OUTPUTS)} or all (default {','.join(DEFAULT_SAVE)}): "
                        "ranks = indexed PNG whose values are the ranks, npz = ranks uint8 + score and confidence "
                        "float16, score = 8-bit gray, heat and overlay = pictures (--pictures)")
    p.add_argument("--pictures", default=PICTURE_FORMAT, choices=PICTURE_FORMATS,
                   help=f"format of the pictures (overlay, heat, --sites' sites picture; default {PICTURE_FORMAT}: "
                        "JPEG quality 90, much faster to encode; png = lossless); ranks, score and npz keep the "
                        "exact values")
    p.add_argument("--depth", default=None, metavar="DIR",
                   help="folder of depth maps <stem>.npy/.png/... (needed by dfi/fusion models)")
    p.add_argument("--tile-px", type=number(128, integer=True, multiple_of=32), default=512,
                   help="largest side run in one pass, a multiple of 32, at least 128 (tiles overlap by 64 px); "
                        "larger is tiled")
    p.add_argument("--threads", type=THREADS, default=None,
                   help="inference threads (per worker with --cluster; at most the CPUs here: more are capped)")
    p.add_argument("--window-px", type=number(64, integer=True), default=None, metavar="N",
                   help="map each photo in windows of N px, each read as an N px photo would be (orthophotos; "
                        f"default: only photos above {LARGE_PHOTO_PX // 1_000_000} MP, in windows of {WINDOW_PX} px); "
                        "ranks and npz stay full size, the pictures are shrunk to 4096 px")
    p.add_argument("--cluster", default=None, metavar="ADDRESS",
                   help="map on a Dask cluster (extra cluster): local:N = N local worker processes, or "
                        "tcp://HOST:PORT of a running scheduler; images may then be fsspec URIs (s3://, http://)")
    p.add_argument("--writers", type=WRITERS, default=2, metavar="N",
                   help="threads that encode and write outputs beside inference (default 2)")
    add_rank_threshold_argument(p)
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    from safeland.cli.sites import add_site_arguments

    add_no_progress_argument(p)
    add_site_arguments(p)
    p.set_defaults(func=handle_map)

    p = subparsers.add_parser("export", help="export a model to ONNX (checked against PyTorch)")
    p.add_argument("--model", default="default", help="'default' or a checkpoint .pt (a safety model or a detector)")
    p.add_argument("--onnx", required=True, metavar="OUT.onnx", help="destination file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing file")
    add_rank_threshold_argument(p)
    p.set_defaults(func=handle_export)


def handle_train(args: argparse.Namespace) -> int:
    return run_training(args.config, args.overrides, out_dir=args.out_dir, resume=args.resume,
                        overwrite=args.overwrite, quiet=args.no_progress)


def handle_forecast_train(args: argparse.Namespace) -> int:
    from safeland.errors import SafelandError

    if args.epochs is not None and args.epochs < 1:
        raise SafelandError(f"--epochs must be >= 1, got {args.epochs}")
    sugar = {"epochs": args.epochs, "loss": args.loss, "seed": args.seed, "max_minutes": args.max_minutes}
    overrides = list(args.overrides) + [f"train.{k}={v}" for k, v in sugar.items() if v is not None]
    return run_training(args.config, overrides, out_dir=args.out_dir, resume=args.resume, overwrite=args.overwrite,
                        quiet=args.no_progress, default_task="forecast")


def run_training(config: str, overrides: list[str], *, out_dir: str | None, resume: bool, overwrite: bool,
                 quiet: bool, default_task: str = "safety") -> int:
    """`train` (and its alias `forecast-train`): load the config, train the stack its task names, report."""
    import json
    import os

    from safeland.training.config import load_config

    from safeland.training.train import train

    overrides = list(overrides)
    if out_dir:
        overrides.append(f"out_dir={out_dir}")
    cfg = load_config(config, overrides, default_task=default_task)
    summary = train(cfg, resume=resume, quiet=quiet, overwrite=overwrite)
    if cfg["task"] == "forecast":
        print(json.dumps({k: v for k, v in summary.items() if k != "history"}, indent=2))
    elif summary["world_size"] == 1 or int(os.environ.get("RANK", 0)) == 0:
        print(f"trained {summary['steps']} steps ({summary['epochs_done']} epochs this run); best "
              f"{summary['monitor']} {summary['best']}; checkpoints {summary['best_path']}, {summary['last']}")
    return 0


# Options of `evaluate` that only one kind of evaluation reads, with their defaults: given with the other kind
# of dataset they are refused rather than silently ignored.
SAFETY_ONLY = {"label_map": None, "haze": 0.0, "margin_px": 0, "backend": "torch", "max_images": None,
               "confusion": None, "threads": None, "rank_threshold": None, "per_class": False, "scheme": "sequence",
               "ground_scale": 1.0}
FORECAST_ONLY = {"scene": None, "frame_step": None, "obs": 8, "pred": 12, "labels": None,
                 "scene_memory": False}


def handle_evaluate(args: argparse.Namespace) -> int:
    from safeland.cli.forecast import FORECAST_DATASETS, evaluate_forecaster

    forecast = args.dataset in FORECAST_DATASETS
    for dest, default in (SAFETY_ONLY if forecast else FORECAST_ONLY).items():
        if getattr(args, dest) != default:
            flag = getattr(args, "_options", {}).get(dest, dest)
            what = "trajectory data (eth_ucy, sdd, mot)" if forecast else "an image dataset"
            raise SafelandError(f"{flag} does not apply to {what}; leave it out")
    if forecast:
        return evaluate_forecaster(args)
    return _evaluate_safety(args)


def _evaluate_safety(args: argparse.Namespace) -> int:
    from safeland.training.evaluate import KEYS, confusion_image, evaluate, format_table
    from safeland.io import refuse_existing_files, write_json, write_png

    png = args.confusion
    if png is None and args.json:
        png = str(Path(args.json).with_suffix("")) + "_confusion.png"
    refuse_existing_files(args.json, png, overwrite=args.overwrite)
    result = evaluate(args.model, args.dataset, args.root, split=args.split, label_map=args.label_map,
                      haze=args.haze, backend=args.backend, scheme=args.scheme, max_images=args.max_images,
                      margin_px=args.margin_px, progress=not args.no_progress, threads=args.threads,
                      per_class=args.per_class, rank_threshold=args.rank_threshold, ground_scale=args.ground_scale,
                      gsd_m=args.gsd_m)
    print(format_table(result))
    if args.json:
        ordered = {k: result[k] for k in KEYS}
        ordered.update({k: v for k, v in result.items() if k not in ordered})
        write_json(args.json, ordered)
        print(f"wrote {args.json}")
    if png:
        write_png(png, confusion_image(result["confusion"], f"{args.dataset}/{args.split} {Path(str(args.model)).name}"))
        print(f"wrote {png}")
    return 0


def _find_depth(depth_dir: Path, stem: str) -> Path:
    for ext in DEPTH_EXTS:
        p = depth_dir / f"{stem}{ext}"
        if p.is_file():
            return p
    raise SafelandError(f"--depth {depth_dir}: no depth map named {stem}.npy/.png/.exr/.tif for image {stem}")


def handle_map(args: argparse.Namespace) -> int:
    import numpy as np

    from safeland.static.predictor import Predictor
    from safeland.io import MIN_IMAGE_PX, check_images, check_out_dir, ensure_out_dir, read_image, refuse_existing
    from safeland.static.mapping import check_save, map_photos, output_paths

    out = check_out_dir(args.out)
    save = check_save(args.save)
    if args.writers < 1:
        raise SafelandError(f"--writers must be at least 1, got {args.writers}")
    args.images = _expand_folders(args.images)
    if args.cluster:
        return _map_on_cluster(args, out, save)
    # every input is decoded (a truncated body shows only then) and sized before the model loads or anything
    # is written
    sizes = check_images(args.images, decode=True, min_px=MIN_IMAGE_PX)
    stems = [Path(p).stem for p in args.images]
    dup = {s for s in stems if stems.count(s) > 1}
    if dup:
        raise SafelandError(f"several images share the name {sorted(dup)[0]!r}; their outputs would collide "
                            "(rename them or run them separately)")
    sites = getattr(args, "sites", False)
    if args.window_px is not None and args.window_px < 64:
        raise SafelandError(f"--window-px must be at least 64, got {args.window_px}")
    windowed = {stem for stem, (w, h) in zip(stems, sizes) if args.window_px is not None or w * h > LARGE_PHOTO_PX}
    if windowed and sites:
        raise SafelandError(f"--sites needs whole photos, but {sorted(windowed)[0]} is mapped in windows (above "
                            f"{LARGE_PHOTO_PX // 1_000_000} MP or --window-px); map it without --sites")
    site_suffixes = ("_sites.json", f"_sites.{args.pictures}") if sites else ()
    if not args.overwrite:
        refuse_existing([f for s in stems for f in output_paths(out, s, save, args.pictures)] +
                        [out / f"{s}{suf}" for s in stems for suf in site_suffixes], out)
    depth_dir = Path(args.depth) if args.depth else None
    if depth_dir is not None and not depth_dir.is_dir():
        raise SafelandError(f"--depth {depth_dir}: no such folder")
    predict_sites = None
    if sites:
        from safeland.cli.sites import check_site_arguments

        check_site_arguments(args, *sizes[0])
    predictor = Predictor.load(args.model, backend=args.backend, tile_px=args.tile_px, threads=args.threads,
                               rank_threshold=args.rank_threshold)
    if predictor.input_mode != "rgb" and depth_dir is None:
        raise SafelandError(f"the model is a {predictor.input_mode}-mode model and needs depth: pass --depth DIR")
    if windowed and predictor.input_mode != "rgb":
        raise SafelandError(f"{sorted(windowed)[0]} is mapped in windows, which needs an rgb-mode model")
    if sites:
        from safeland.cli.sites import site_map_predictor

        predict_sites = site_map_predictor(args, predictor)
    elif getattr(args, "gsd_m", None) is not None:  # the photos' ground resolution: maps at the working one
        def predict_sites(rgb, dfi):
            return predictor.predict(rgb, dfi, gsd_m=args.gsd_m), None
    from tqdm import tqdm

    out = ensure_out_dir(out)

    def read(path, stem):
        rgb = read_image(path)
        dfi = None
        if predictor.input_mode != "rgb":
            from safeland.static.cues import dfi as make_dfi, read_depth, up_from_pitch

            depth = read_depth(_find_depth(depth_dir, stem))
            if depth.shape != rgb.shape[:2]:
                raise SafelandError(f"depth map for {stem} is {depth.shape[1]}x{depth.shape[0]} px but the image "
                                    f"is {rgb.shape[1]}x{rgb.shape[0]} px")
            dfi = make_dfi(depth, hfov_deg=getattr(args, "fov_deg", None),
                           up=up_from_pitch(getattr(args, "pitch_deg", 0.0) or 0.0))
        return rgb, dfi

    def after(rgb, chosen, stem):
        from safeland.cli.sites import handle_sites

        site_map, selection = chosen
        handle_sites(args, rgb, site_map, out, stem, selection, pictures=args.pictures)

    jobs = [(p, s) for p, s in zip(args.images, stems) if s not in windowed]
    if windowed:
        from safeland.static.mapping import map_in_windows, read_large_photo

        for path, stem in zip(args.images, stems):
            if stem in windowed:
                window = args.window_px or WINDOW_PX
                map_in_windows(predictor, read_large_photo(path), out, stem, save, pictures=args.pictures,
                               window_px=window)
                print(f"{path}: mapped in windows of {window} px -> {out}/{stem}_*")
    bar = tqdm(total=len(jobs), desc="map", unit="photo", disable=args.no_progress or len(jobs) < 2)

    def report(path, stem, smap):
        counts = np.bincount(smap.ranks.ravel(), minlength=5)[:5] / smap.ranks.size
        bar.update(1)
        bar.write(f"{path}: {smap.shape[1]}x{smap.shape[0]} px, ranks VU..VS " +
                  " ".join(f"{c:.0%}" for c in counts) + f" -> {out}/{stem}_*", file=sys.stdout)

    predictor.network_s = 0.0  # the summary's network share is that of these photos
    times = map_photos(predictor, jobs, out, save, pictures=args.pictures, read=read, predict=predict_sites, after=after if sites else None,
                       writers=1 if getattr(args, "mavlink", None) else args.writers,  # targets in photo order
                       on_result=report)
    bar.close()
    if not jobs:
        return 0
    share = predictor.network_s / times.wall_s if times.wall_s > 0 else 0.0
    print(f"mapped {times.n} photo(s) in {times.wall_s:.2f} s ({times.per_second:.2f} photos/s; network "
          f"{share:.0%} of the time)")
    return 0


def _expand_folders(items: list[str]) -> list[str]:
    """Folders among the images stand for the photos in them (sorted by name)."""
    from safeland.io import IMAGE_SUFFIXES

    out = []
    for item in items:
        if "://" not in item and Path(item).is_dir():
            found = sorted(str(f) for f in Path(item).iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise SafelandError(f"{item}: a folder without .jpg/.png/.tif photos")
            out.extend(found)
        else:
            out.append(item)
    return out


def _map_on_cluster(args: argparse.Namespace, out: Path, save) -> int:
    from safeland.static.cluster import map_on_dask, source_stem
    from safeland.io import MIN_IMAGE_PX, check_images, refuse_existing
    from safeland.static.mapping import output_paths

    if getattr(args, "sites", False) or args.depth or args.window_px:
        raise SafelandError("--cluster maps whole photos with rgb models: drop --sites, --depth and --window-px")
    local = [s[len("file://"):] if s.startswith("file://") else s for s in args.images]
    # local photos are decoded in full here, as plain `map` does, before a worker starts; remote URIs are read by
    # the workers, and a failure there leaves none of the run's outputs (map_on_dask's staging folder)
    check_images([s for s in local if "://" not in s], decode=True, min_px=MIN_IMAGE_PX)
    if not args.overwrite:
        refuse_existing([f for s in args.images for f in output_paths(out, source_stem(s), save, args.pictures)],
                        out)
    import time

    t = time.perf_counter()
    files = map_on_dask(args.images, out, address=args.cluster, model=args.model, backend=args.backend,
                        save=save, pictures=args.pictures, tile_px=args.tile_px, threads=args.threads or 1,
                        rank_threshold=args.rank_threshold, writers=args.writers)
    wall = time.perf_counter() - t
    print(f"mapped {len(args.images)} photo(s) on {args.cluster} in {wall:.2f} s "
          f"({len(args.images) / wall:.2f} photos/s, start-up included); {len(files)} files in {out}")
    return 0


def handle_export(args: argparse.Namespace) -> int:
    from safeland.models.onnx import export_onnx
    from safeland.io import refuse_existing_files

    dest = Path(args.onnx)
    if dest.suffix.lower() != ".onnx":
        raise SafelandError(f"--onnx {dest}: the file name must end in .onnx")
    refuse_existing_files(dest, overwrite=args.overwrite)
    from safeland.models import load_model

    model, ckpt = load_model(args.model, return_checkpoint=True)
    if model.output_kind == "detections":  # a detector: its own graph (peaks, size, offset) and metadata
        from safeland.dynamic.detect.runners import trained_input_px
        from safeland.dynamic.detect.export import export_detector_onnx

        report = export_detector_onnx(model, dest, input_px=trained_input_px(ckpt),
                                      ground=(ckpt.get("extra") or {}).get("ground"))
        print(f"wrote {dest} ({report['size_mb']} MB); parity with PyTorch: max diff {report['max_abs_diff']:.2e}, "
              f"peak mismatches {report['peak_mismatch']}")
        return 0
    report = export_onnx(args.model, dest, rank_threshold=0.5 if args.rank_threshold is None else args.rank_threshold)
    print(f"wrote {dest} ({report['size_mb']} MB); parity with PyTorch: max score diff "
          f"{report['max_score_diff']:.2e}, rank mismatches {report['rank_mismatch']}")
    return 0
