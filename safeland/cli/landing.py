"""`safeland evaluate-landing`: the landing-safety benchmark on a dataset split (see safeland/landing/benchmark.py)."""

from __future__ import annotations

import argparse
import sys

from safeland.cli import add_no_progress_argument
from safeland.cli.numbers import COUNT, FRACTION, NON_NEGATIVE, POSITIVE, RANK, THREADS

# Ground scale of the shared datasets: both are nadir-ish drone photos at about 0.02 m/px (median car length
# in the masks ~ 210-230 px for a ~4.5 m car, Semantic Drone 1500x1000 and AeroScapes 1280x720;
# benchmarks/bench_landing.py). The library's default footprint (0.5 m aircraft + 0.5 m margin on every side)
# is then a 1.5 m disc = 75 px across.
DEFAULT_GSD_M = 0.02


def register(subparsers) -> None:
    from safeland.cli.model import add_rank_threshold_argument
    from safeland.landing.spec import DEFAULT_FOOTPRINT_M, DEFAULT_MARGIN_M

    p = subparsers.add_parser(
        "evaluate-landing",
        help="landing-safety benchmark: pick a site on predicted maps, judge it on ground truth",
        description="For every image of a dataset split, choose the top landing site on the model's safety map "
                    "and judge it on the ground-truth ranks; the same for an oracle (choosing on the ground "
                    "truth) and the naive image-centre policy. Prints and optionally writes JSON.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--model", default="default", help="'default', a checkpoint path, or an .onnx file")
    p.add_argument("--backend", choices=("torch", "onnx"), default="torch")
    p.add_argument("--device", default="cpu", help="torch device, e.g. cuda")
    p.add_argument("--threads", type=THREADS, default=None, help="intra-op threads for the model (default: library's)")
    add_rank_threshold_argument(p)
    p.add_argument("--dataset", required=True, help="dataset reader name (e.g. semantic_drone, aeroscapes)")
    p.add_argument("--root", required=True, help="dataset folder")
    p.add_argument("--split", default="test", help="split to evaluate")
    p.add_argument("--label-map", default=None, help="label map name or file (default: the dataset's own)")
    p.add_argument("--footprint-px", type=POSITIVE, default=None, metavar="D",
                   help="aircraft diameter in pixels, margin included (instead of --footprint-m / --gsd-m)")
    p.add_argument("--footprint-m", type=POSITIVE, default=None, metavar="D",
                   help=f"aircraft diameter in metres, rotor tip to tip (default {DEFAULT_FOOTPRINT_M}); "
                        "--margin-m is added on every side")
    p.add_argument("--margin-m", type=NON_NEGATIVE, default=None, metavar="M",
                   help=f"clearance added on every side of the footprint, metres (default {DEFAULT_MARGIN_M}; "
                        "0 with --footprint-px)")
    p.add_argument("--gsd-m", type=POSITIVE, default=None, metavar="M",
                   help=f"metres per pixel of the images at 1x (at --ground-scale F: M / F). Given, it is the images' "
                        f"ground resolution, which the model resamples to its working one (docs/ground_scale.md); "
                        f"left out, {DEFAULT_GSD_M} is assumed for the footprint only")
    p.add_argument("--mode", choices=("nominal", "emergency", "threshold"), default="nominal")
    p.add_argument("--min-rank", type=RANK, default=None, help="lowest landable rank 0..4 (threshold mode)")
    p.add_argument("--min-confidence", type=FRACTION, default=0.5)
    p.add_argument("--zooms", default="1,2", metavar="Z[,Z...]",
                   help="working-resolution factors of the model's map; several = the most cautious merge "
                        "(Predictor.predict_cautious: landable only where every resolution agrees); 1 = one pass")
    from safeland.cli.sites import add_check_arguments, add_zoom_tiles_argument

    add_zoom_tiles_argument(p)
    add_check_arguments(p)
    p.add_argument("--ground-scale", type=POSITIVE, default=1.0, metavar="F",
                   help="the model sees every photo resized by F (0.5 = half the pixels per metre, as from twice "
                        "the altitude; 0.25 ~ 8 cm/px) with its working resolution scaled alike; sites are judged "
                        "on the photo's own ground truth")
    p.add_argument("--limit", type=COUNT, default=None, help="evaluate only the first N images")
    p.add_argument("--json", default=None, metavar="OUT", help="write the results (with per-image decisions) here")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    add_no_progress_argument(p)
    p.set_defaults(func=handler)


def _table(result: dict) -> str:
    keys = ("unsafe_landing_rate", "near_miss_rate", "refusal_rate", "availability", "mean_gt_rank_in_site")
    lines = [f"{'policy':<8} {'n':>4} " + " ".join(f"{k:>21}" for k in keys)]
    for policy in ("model", "oracle", "center"):
        r = result[policy]
        cells = " ".join(f"{'-' if r[k] is None else format(r[k], '.4f'):>21}" for k in keys)
        lines.append(f"{policy:<8} {r['n_images']:>4} {cells}")
    ratio = result.get("availability_vs_oracle")
    lines.append(f"model availability / oracle availability: {'-' if ratio is None else format(ratio, '.3f')}")
    return "\n".join(lines)


def handler(args) -> int:
    from safeland.errors import SafelandError
    from safeland.io import refuse_existing_files
    from safeland.landing import evaluate_landing

    refuse_existing_files(args.json, overwrite=args.overwrite)
    if args.footprint_px is not None and (args.footprint_m is not None or args.gsd_m is not None):
        raise SafelandError("give either --footprint-px or --footprint-m with --gsd-m, not both")
    if args.limit is not None and args.limit < 1:
        raise SafelandError(f"--limit must be a positive number of images, got {args.limit}")
    from safeland.training.datasets import create_reader
    from safeland.static.predictor import Predictor
    from safeland.landing import LandingSpec

    gsd_m = None if args.footprint_px is not None else (DEFAULT_GSD_M if args.gsd_m is None else args.gsd_m)
    spec = LandingSpec(footprint_px=args.footprint_px, footprint_m=args.footprint_m, margin_m=args.margin_m,
                       gsd_m=gsd_m, mode=args.mode, min_rank=args.min_rank, min_confidence=args.min_confidence,
                       top_k=1)

    reader = create_reader(args.dataset, args.root)
    samples = list(reader.samples(args.split))
    if args.limit:
        samples = samples[:args.limit]
    label_map = args.label_map or getattr(reader, "default_label_map", None)
    if label_map is None:
        raise SafelandError(f"--dataset {args.dataset}: the masks need a label map; pass --label-map NAME|FILE")
    from safeland.cli.sites import check_members, disagreement_record, parse_views, parse_zooms
    from safeland.landing import landing_map_predictor
    from safeland.landing.benchmark import scaled_spec
    from safeland.static.merge import refuse_where
    import numpy as np

    zooms = parse_zooms(args.zooms)
    views = parse_views(args.check_views)
    if args.max_disagreement is not None and 1.0 not in zooms:
        raise SafelandError("--max-disagreement compares views with the 1x map: include 1 in --zooms")
    predictor = Predictor.load(args.model, backend=args.backend, device=args.device, threads=args.threads,
                               rank_threshold=args.rank_threshold).for_ground_scale(args.ground_scale)
    seen = scaled_spec(spec, args.ground_scale)  # the spec of the photos as the model sees them
    known = args.gsd_m is not None  # the images' own ground resolution, not only the footprint's assumption
    gsd = seen.gsd_m if known else None
    if zooms == (1.0,) and args.max_disagreement is None:
        landing_map = predictor.predict if gsd is None else (lambda rgb: predictor.predict(rgb, gsd_m=gsd))
    elif 1.0 in zooms:
        both = landing_map_predictor(predictor, zooms, seen, args.zoom_tiles, args.max_disagreement, views,
                                     check_members(args, args.ground_scale), ground_known=known)
        landing_map = lambda rgb: both(rgb)[1]  # noqa: E731
    else:
        landing_map = lambda rgb: predictor.predict_cautious(rgb, zooms=zooms, gsd_m=gsd)  # noqa: E731

    too_coarse = getattr(predictor, "ground_refusal", lambda g: None)(gsd)

    def predict(rgb):
        m = landing_map(rgb)
        if too_coarse:  # ground too coarse for the model: `map --sites` refuses, so no landing here either
            return refuse_where(m, np.ones(m.shape, bool))
        return m
    result = evaluate_landing(predict, samples, spec, label_map, progress=not args.no_progress,
                              per_image=args.json is not None, ground_scale=args.ground_scale)
    # "model" already holds the model policy's figures, so the checkpoint goes under "model_path".
    result = {"dataset": args.dataset, "split": args.split, "model_path": str(args.model), "zooms": list(zooms),
              "disagreement_check": disagreement_record(args), **result}
    print(_table(result))
    if args.json:
        from safeland.io import write_json
        write_json(args.json, result)
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
