"""A detector checkpoint on a detect config's validation sets, as training validates (`safeland.training.detect.
validate`: whole frames, mean of the sets' mAP@50): the figure to compare a training run with the shipped model.

    python benchmarks/val_detect_config.py configs/detect_v2.yaml [--model default|PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.dynamic.detect.detector import DEFAULT_DETECTOR  # noqa: E402
from safeland.models import load_model  # noqa: E402
from safeland.training.config import load_config  # noqa: E402
from safeland.training.data import data_root  # noqa: E402
from safeland.training.detect import build_val_sets, validate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--model", default="default")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    cfg = load_config(args.config)
    net = load_model(DEFAULT_DETECTOR if args.model == "default" else args.model)
    r = validate(net, build_val_sets(cfg, data_root(cfg)), full_frame_px=int(cfg["data"]["full_frame_px"]))
    print(json.dumps({"model": args.model, "map50": round(r["map50"], 4), "n_images": r["n_images"],
                      "sets": {k: round(v["map50"], 4) for k, v in r["sets"].items()}}))


if __name__ == "__main__":
    main()
