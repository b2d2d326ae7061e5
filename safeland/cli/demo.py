"""`safeland demo`: the whole pipeline on a synthetic scene (no data, no network)."""

from __future__ import annotations

from safeland.cli.numbers import SEED


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo", help="synthesise a scene and run everything: cues, safety map, landing sites, motion",
        description="Render a seeded synthetic aerial scene and a short flight, run the shipped model, "
                    "landing-site selection, ego-motion, tracking and forecasting, and write PNGs and report.md.")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--overwrite", action="store_true", help="replace the files of an earlier demo in --out")
    p.add_argument("--seed", type=SEED, default=7, help="scene seed (default 7)")
    p.add_argument("--model", default="default", help="'default' (shipped) or a checkpoint path")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from safeland.demo import run_demo

    report = run_demo(args.out, seed=args.seed, model=args.model, overwrite=args.overwrite)
    print(f"wrote {report} and its pictures")
    return 0
