"""OR-SLZNet vs SEG-SLZNet on Mid-Air by cross-validation over its flight groups (the thesis' central claim).

Mid-Air's shared copy has 30 frames in 14 flight groups; the sequence split tests on 6 frames from two
groups, a quarter of them a lake that the validation split lacks, so one seed or one split cannot settle
whether OR-SLZNet's very-unsafe AMSE is lower than SEG-SLZNet's. This trains the four Mid-Air-only
comparison configs (`configs/compare_midair_{or,seg}_{rgb,fusion}.yaml`, unchanged but for the split) on
each fold of the `fold:F/N` scheme (fold F tests, fold F+1 selects the checkpoint, the rest trains), scores
each fold's test frames, and pools the confusion matrices of all folds, so every one of the 30 frames is
scored once by a model that never saw its flight group.

    python benchmarks/midair_crossval.py [--train] [--runs runs/midair_cv] [--folds 5] [--seed 0]
        [--models or_rgb,seg_rgb,or_fusion,seg_fusion] [--data ../shared/data]

Without --train it only scores the runs that exist (`<runs>/<model>_f<F>/best.pt`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("or_rgb", "seg_rgb", "or_fusion", "seg_fusion")
RANKS = ("very_unsafe", "unsafe", "moderately_safe", "safe", "very_safe")


def fold_config(model: str, fold: int, folds: int, out: Path) -> Path:
    """A config that is configs/compare_midair_<model>.yaml with the fold's train and val splits."""
    entry = {"dataset": "midair", "root": "midair", "label_map": "midair-train", "scheme": f"fold:{fold}/{folds}"}
    cfg = {"base": str(ROOT / "configs" / f"compare_midair_{model}.yaml"), "out_dir": str(out),
           "data": {"train": [dict(entry, split="train")], "val": [dict(entry, split="val")]}}
    path = out.parent / f"{out.name}.json"  # JSON is YAML: the config reader takes it
    out.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cfg, indent=1))
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", action="store_true", help="train the runs that are missing (1-4 min each here)")
    ap.add_argument("--runs", default="runs/midair_cv", help="folder of the runs <model>_f<F>")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0, help="training seed of the runs it trains")
    ap.add_argument("--models", default=",".join(MODELS), help="comma-separated subset of " + ", ".join(MODELS))
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"), help="shared data folder")
    args = ap.parse_args()

    from safeland.training.evaluate import evaluate
    from safeland.metrics import rank_metrics_from_confusion

    runs = Path(args.runs)
    models = [m for m in MODELS if m in args.models.split(",")]
    pooled, per_fold = {}, {}
    for model in models:
        for f in range(args.folds):
            out = runs / f"{model}_f{f}"
            if not (out / "best.pt").is_file():
                if not args.train:
                    continue
                cmd = ["safeland", "train", str(fold_config(model, f, args.folds, out)), "--no-progress",
                       "--set", f"data.root={args.data}", "--set", f"seed={args.seed}"]
                print("+", " ".join(cmd), flush=True)
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            r = evaluate(str(out / "best.pt"), "midair", Path(args.data) / "midair", split="test",
                         scheme=f"fold:{f}/{args.folds}", label_map="midair-train", progress=False, threads=1)
            per_fold.setdefault(model, []).append(r["amse"]["very_unsafe"])
            pooled[model] = pooled.get(model, 0) + np.asarray(r["confusion"], np.int64)
    print(f"\nMid-Air, {args.folds}-fold cross-validation over flight groups, -train map, alpha 1, beta 3")
    print("| model | VU AMSE per fold | pooled mIoU | pooled AMSE " + " | ".join(RANKS) + " | total |")
    print("|---|---|---|" + "---|" * (len(RANKS) + 1))
    for model in models:
        if model not in pooled:
            continue
        m = rank_metrics_from_confusion(pooled[model])
        folds = " / ".join(f"{v:.2f}" if v is not None else "-" for v in per_fold[model])
        cells = " | ".join("-" if m["amse"][k] is None else f"{m['amse'][k]:.3f}" for k in RANKS)
        print(f"| {model} | {folds} | {m['miou']:.3f} | {cells} | {m['amse']['total']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
