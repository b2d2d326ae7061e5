"""Write a model's ground resolutions (`safeland.ground.ModelGround`) into its checkpoint's `extra["ground"]`.

    python scripts/record_ground.py CHECKPOINT --working 0.04 --train 0.01,0.06 --resolves 0.08 [--note TEXT]

The weights and everything else in the file stay as they are; the file is replaced atomically. The figures come
from benchmarks/ground_resolution.py (the training band) and benchmarks/val_ground.py or
benchmarks/val_detect_ground.py (the working and the coarsest resolution, chosen on validation).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from safeland.ground import ModelGround  # noqa: E402
from safeland.io import atomic_path, read_torch_file  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--working", type=float, required=True)
    ap.add_argument("--train", required=True, help="finest,coarsest metres per pixel of the training inputs")
    ap.add_argument("--resolves", type=float, required=True)
    ap.add_argument("--note", default="")
    args = ap.parse_args()
    import torch

    ground = ModelGround(args.working, tuple(float(v) for v in args.train.split(",")), args.resolves)
    ckpt = read_torch_file(args.checkpoint, "give a safeland checkpoint")
    extra = dict(ckpt.get("extra") or {})
    extra["ground"] = {**ground.record(), **({"note": args.note} if args.note else {})}
    ckpt["extra"] = extra
    with atomic_path(args.checkpoint) as tmp:
        torch.save(ckpt, tmp)
    print(f"{args.checkpoint}: extra['ground'] = {extra['ground']}")


if __name__ == "__main__":
    main()
