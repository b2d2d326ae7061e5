"""`safeland forecast-ensemble`, the alias `forecast-eval` (= `evaluate` on a trajectory dataset) and the options
of trajectory evaluation; the alias `forecast-train` (= `train` with task: forecast) sits beside `train` in
`cli/model.py`.

The forecaster trains and evaluates through the one stack (`safeland train CONFIG`, `safeland evaluate
--dataset eth_ucy|sdd|mot`); the aliases keep the older spellings working and add nothing of their own.
"""

from __future__ import annotations

import argparse
import json

from safeland.cli.numbers import COUNT, POSITIVE, number

FORECAST_DATASETS = ("eth_ucy", "sdd", "mot")


def add_forecast_eval_arguments(e: argparse.ArgumentParser) -> None:
    """The options that only trajectory evaluation reads (shared by `evaluate` and `forecast-eval`)."""
    g = e.add_argument_group("trajectory forecasters (--dataset eth_ucy, sdd or mot)")
    g.add_argument("--scene", help="ETH/UCY scene; SDD split (train/val/test/all), scene or scene/videoN "
                                   "(default test)")
    g.add_argument("--frame-step", type=COUNT, help="SDD/MOT subsampling in frames (SDD default 12 = 2.5 fps)")
    g.add_argument("--obs", type=number(2, integer=True), default=8, help="observed steps")
    g.add_argument("--pred", type=COUNT, default=12, help="predicted steps")
    g.add_argument("--gsd-m", type=POSITIVE, help="metres per pixel: of MOT data; of an image dataset's photos at 1x "
                   "(their ground resolution, given to the model; at --ground-scale F they have G / F)")
    g.add_argument("--m-per-px", dest="gsd_m", type=POSITIVE, help=argparse.SUPPRESS)  # the old spelling
    g.add_argument("--labels", help="SDD classes to keep, comma separated (e.g. Pedestrian)")
    g.add_argument("--scene-memory", action="store_true",
                   help="correct each forecast with the errors made on earlier agents of the same recording that "
                        "were near and moving alike, replayed in time order (docs/forecast.md, 'Scene memory'); "
                        "needs metres")


def register(subparsers) -> None:
    n = subparsers.add_parser("forecast-ensemble", help="combine trained seq2seq checkpoints into one ensemble",
                              description="Write one checkpoint whose prediction is the mean of the members' "
                                          "(e.g. the same config trained with different --seed); its sigma is "
                                          "re-calibrated on the first member's validation windows.")
    n.add_argument("members", nargs="+", help="member checkpoints (model.pt of forecast training runs)")
    n.add_argument("--out", required=True, help="ensemble checkpoint to write (.pt)")
    n.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    n.set_defaults(func=_ensemble)

    e = subparsers.add_parser("forecast-eval", help="alias of `evaluate` on ETH/UCY, SDD or MOT trajectories",
                              description="ADE/FDE of constant velocity or a seq2seq checkpoint (the same as "
                                          "`safeland evaluate --dataset eth_ucy|sdd|mot`); prints JSON with n, ade, "
                                          "fde (data units), ade_m/fde_m where a scale is known, and nll, nll_m, "
                                          "within_2sigma where the model gives a sigma.")
    e.add_argument("--dataset", required=True, choices=list(FORECAST_DATASETS))
    e.add_argument("--root", required=True, help="eth_ucy folder, sdd folder, or a MOT file / sequence folder")
    e.add_argument("--split", default="test", choices=["train", "val", "test"], help="ETH/UCY split")
    e.add_argument("--model", default="cv", help="cv, seq2seq or default (shipped weights) or a checkpoint path")
    add_forecast_eval_arguments(e)
    e.add_argument("--json", help="also write the result here")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    e.set_defaults(func=evaluate_forecaster)


def _ensemble(args: argparse.Namespace) -> int:
    from safeland.training.forecast import build_ensemble
    from safeland.io import refuse_existing_files

    if not args.overwrite:
        refuse_existing_files(args.out)
    s = build_ensemble(args.members, args.out)
    print(json.dumps(s, indent=2))
    return 0


def evaluate_forecaster(args: argparse.Namespace) -> int:
    """ADE/FDE of a forecaster (`evaluate` on a trajectory dataset, and `forecast-eval`): JSON to stdout and
    `--json`."""
    from safeland.errors import SafelandError
    from safeland.dynamic.forecast.evaluate import evaluate
    from safeland.io import refuse_existing_files, write_json

    if not args.overwrite:
        refuse_existing_files(args.json)
    if args.gsd_m is not None and not args.gsd_m > 0:
        raise SafelandError(f"--gsd-m must be positive, got {args.gsd_m}")
    if args.split not in ("train", "val", "test"):
        raise SafelandError(f"--split {args.split!r}: trajectory data has the splits train, val and test")
    labels = tuple(x.strip() for x in args.labels.split(",")) if args.labels else None
    res = evaluate(args.dataset, args.root, model=args.model, obs=args.obs, pred=args.pred, scene=args.scene,
                   split=args.split, frame_step=args.frame_step, gsd_m=args.gsd_m, labels=labels,
                   scene_memory={} if args.scene_memory else None)
    print(json.dumps(res, indent=2))
    if args.json:
        write_json(args.json, res)
    return 0
