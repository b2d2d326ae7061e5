"""`safeland forecast-train`, `safeland forecast-ensemble` and `safeland forecast-eval`."""

from __future__ import annotations

import argparse
import json

from safeland.cli import add_no_progress_argument
from safeland.cli.numbers import COUNT, POSITIVE, SEED, number


def register(subparsers) -> None:
    p = subparsers.add_parser("forecast-train", help="train the seq2seq trajectory forecaster from a YAML config",
                              description="Train the seq2seq LSTM forecaster (checkpoints every epoch into the "
                                          "config's out folder; model.pt = best weights with sigma).")
    p.add_argument("config", help="YAML config, e.g. configs/forecast.yaml")
    p.add_argument("--resume", action="store_true", help="continue from <out>/last.pt")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh in an out folder that holds an earlier run (replaces its checkpoints)")
    p.add_argument("--out", help="override the config's out folder")
    p.add_argument("--epochs", type=COUNT, help="override train.epochs")
    p.add_argument("--max-minutes", type=POSITIVE, help="override train.max_minutes (stop at an epoch boundary)")
    p.add_argument("--loss", choices=["mse", "l2"], help="override train.loss (mse = thesis; l2 = mean distance)")
    p.add_argument("--seed", type=SEED, help="override train.seed (e.g. to train ensemble members)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set model.heading_frame=true (repeatable)")
    add_no_progress_argument(p)
    p.set_defaults(func=_train)

    n = subparsers.add_parser("forecast-ensemble", help="combine trained seq2seq checkpoints into one ensemble",
                              description="Write one checkpoint whose prediction is the mean of the members' "
                                          "(e.g. the same config trained with different --seed); its sigma is "
                                          "re-calibrated on the first member's validation windows.")
    n.add_argument("members", nargs="+", help="member checkpoints (model.pt of forecast-train runs)")
    n.add_argument("--out", required=True, help="ensemble checkpoint to write (.pt)")
    n.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    n.set_defaults(func=_ensemble)

    e = subparsers.add_parser("forecast-eval", help="ADE/FDE of a trajectory predictor on ETH/UCY, SDD or MOT",
                              description="Evaluate constant velocity or a seq2seq checkpoint; prints JSON with "
                                          "n, ade, fde (data units), ade_m/fde_m where a scale is known, and "
                                          "nll, nll_m, within_2sigma where the model gives a sigma.")
    e.add_argument("--dataset", required=True, choices=["eth_ucy", "sdd", "mot"])
    e.add_argument("--root", required=True, help="eth_ucy folder, sdd folder, or a MOT file / sequence folder")
    e.add_argument("--scene", help="ETH/UCY scene; SDD split (train/val/test/all), scene or scene/videoN "
                                   "(default test)")
    e.add_argument("--split", default="test", choices=["train", "val", "test"], help="ETH/UCY split")
    e.add_argument("--frame-step", type=COUNT, help="SDD/MOT subsampling in frames (SDD default 12 = 2.5 fps)")
    e.add_argument("--obs", type=number(2, integer=True), default=8, help="observed steps")
    e.add_argument("--pred", type=COUNT, default=12, help="predicted steps")
    e.add_argument("--model", default="cv", help="cv, seq2seq (shipped weights) or a checkpoint path")
    e.add_argument("--gsd-m", type=POSITIVE, help="metres per pixel for MOT data")
    e.add_argument("--m-per-px", dest="gsd_m", type=POSITIVE, help=argparse.SUPPRESS)  # the old spelling
    e.add_argument("--labels", help="SDD classes to keep, comma separated (e.g. Pedestrian)")
    e.add_argument("--scene-memory", action="store_true",
                   help="correct each forecast with the errors made on earlier agents of the same recording that "
                        "were near and moving alike, replayed in time order (docs/forecast.md, 'Scene memory'); "
                        "needs metres")
    e.add_argument("--json", help="also write the result here")
    e.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    e.set_defaults(func=_eval)


def _train(args: argparse.Namespace) -> int:
    from safeland.errors import SafelandError
    from safeland.forecast.train import load_config, train

    cfg = load_config(args.config, args.overrides, out=args.out or None)
    if args.epochs is not None:
        if args.epochs < 1:
            raise SafelandError(f"--epochs must be >= 1, got {args.epochs}")
        cfg["train"]["epochs"] = args.epochs
    if args.loss:
        cfg["train"]["loss"] = args.loss
    if args.seed is not None:
        cfg["train"]["seed"] = args.seed
    if args.max_minutes is not None:
        cfg["train"]["max_minutes"] = args.max_minutes
    s = train(cfg, resume=args.resume, progress=not args.no_progress, overwrite=args.overwrite)
    print(json.dumps({k: v for k, v in s.items() if k != "history"}, indent=2))
    return 0


def _ensemble(args: argparse.Namespace) -> int:
    from safeland.forecast.train import build_ensemble
    from safeland.io import refuse_existing_files

    if not args.overwrite:
        refuse_existing_files(args.out)
    s = build_ensemble(args.members, args.out)
    print(json.dumps(s, indent=2))
    return 0


def _eval(args: argparse.Namespace) -> int:
    from safeland.errors import SafelandError
    from safeland.forecast.evaluate import evaluate
    from safeland.io import refuse_existing_files, write_json

    if not args.overwrite:
        refuse_existing_files(args.json)
    if args.gsd_m is not None and not args.gsd_m > 0:
        raise SafelandError(f"--gsd-m must be positive, got {args.gsd_m}")
    labels = tuple(x.strip() for x in args.labels.split(",")) if args.labels else None
    res = evaluate(args.dataset, args.root, model=args.model, obs=args.obs, pred=args.pred, scene=args.scene,
                   split=args.split, frame_step=args.frame_step, gsd_m=args.gsd_m, labels=labels,
                   scene_memory={} if args.scene_memory else None)
    print(json.dumps(res, indent=2))
    if args.json:
        write_json(args.json, res)
    return 0
