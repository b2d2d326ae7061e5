"""Validation mIoU of a safety model on the three shared datasets (-train maps), per dataset and pooled.

The same protocol as the test tables of docs/results.md (`safeland.training.evaluate`: the model's `Predictor`, maps at
the images' own resolution, ignored pixels excluded), on the validation splits, plus the pooled confusion of
the three: the figure used to choose models. Optionally with other ordinal decoding thresholds (`--thresholds
0.75` or `--thresholds 0.5,0.5,0.5,0.75`: rank >= k where P(Y >= k) exceeds the k-th value), to measure
cost-sensitive decoding (one value for all k is what `Predictor.load(..., rank_threshold=)` and the CLI's
`--rank-threshold` offer; per-k values exist only here, for the experiment).

`--flip-tta` also scores test-time augmentation: the mean of the network outputs for the image and its mirror
image (mirrored back) before decoding.

Run: python benchmarks/val_static.py [--model default|PATH] [--split val] [--thresholds T[,T,T,T] ...] [--flip-tta]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.training.evaluate import evaluate  # noqa: E402
from safeland.static.predictor import Predictor  # noqa: E402
from safeland.metrics import rank_metrics_from_confusion  # noqa: E402

DATA = Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data"))
DATASETS = ("aeroscapes", "semantic_drone", "midair")


@contextlib.contextmanager
def decoding_thresholds(taus: list[float] | None):
    """Temporarily decode ordinal outputs as rank = #{k : P(Y >= k) > taus[k]} (None = unchanged, 0.5)."""
    dec = importlib.import_module("safeland.models.decode")  # the module, not the function of that name
    original = dec.decode
    if taus is None:
        yield
        return
    import torch

    def decode(kind, outputs, levels=5, rank_threshold=0.5):
        score, ranks, conf = original(kind, outputs, levels, rank_threshold)
        if kind != "ordinal":
            return score, ranks, conf
        p = torch.sigmoid(outputs["logits"].float())
        q = torch.cummin(p, dim=1).values  # the consistent (non-increasing) P(Y >= k) of the decoder
        t = torch.tensor(taus, dtype=q.dtype).view(1, -1, 1, 1)
        return score, (q > t).long().sum(1), conf

    dec.decode = decode
    try:
        yield
    finally:
        dec.decode = original


def flip_tta(model):
    """`model` whose outputs are averaged with those for the left-right mirrored input (mirrored back)."""
    import torch

    class FlipTTA(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.inner = model
            self.output_kind, self.levels, self.input_mode = model.output_kind, model.levels, model.input_mode

        def forward(self, image, dfi=None):
            a = self.inner(image, dfi)
            b = self.inner(torch.flip(image, [-1]), None if dfi is None else torch.flip(dfi, [-1]))
            return {k: 0.5 * (v + torch.flip(b[k], [-1])) if torch.is_tensor(v) and v.dim() == 4 else v
                    for k, v in a.items()}

    return FlipTTA()


def parse_thresholds(text: str) -> list[float]:
    vals = [float(v) for v in text.split(",")]
    return vals * 4 if len(vals) == 1 else vals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--split", default="val")
    ap.add_argument("--thresholds", nargs="*", default=[], help="decoding variants besides 0.5, e.g. 0.75")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--flip-tta", action="store_true", help="also score mirror test-time augmentation")
    args = ap.parse_args()
    predictor = Predictor.load(args.model, threads=args.threads)
    for variant in [None, *args.thresholds]:
        score(predictor, args.split, variant)
    if args.flip_tta:
        predictor.runner.wrapper.model = flip_tta(predictor.runner.wrapper.model)
        score(predictor, args.split, None, name="0.5, flip TTA")


def score(predictor, split: str, variant: str | None, name: str | None = None) -> None:
    """Print the per-dataset and pooled figures of one decoding variant (None = the shipped 0.5)."""
    taus = None if variant is None else parse_thresholds(variant)
    cms, cells = [], []
    with decoding_thresholds(taus):
        for ds in DATASETS:
            r = evaluate(predictor=predictor, dataset=ds, root=DATA / ds, split=split,
                         label_map=f"{ds}-train", progress=False)
            cm = np.array(r["confusion"])
            cms.append(cm)
            cells.append(f"{ds} mIoU {r['miou']:.4f} VU-AMSE {r['amse']['very_unsafe']:.2f} "
                         f"(very-safe px predicted {int(cm[:, 4].sum())})")
    pooled = rank_metrics_from_confusion(sum(cms))
    name = name or ("0.5" if taus is None else ",".join(f"{t:g}" for t in taus))
    print(f"thresholds {name}: pooled {split} mIoU {pooled['miou']:.4f} AMSE total "
          f"{pooled['amse']['total']:.3f} | " + " | ".join(cells), flush=True)


if __name__ == "__main__":
    main()
