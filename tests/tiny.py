"""A tiny OR-SLZNet for tests that need a real checkpoint without paying for the real encoder."""

from pathlib import Path

import torch

from safeland.models import create_model, save_checkpoint

# Constructor arguments of an OR-SLZNet small enough to run a 64 px image in milliseconds (no mode given).
TINY_OR_SLZNET = dict(rgb_encoder="plain", pretrained=False, dfi_widths=(8, 8, 16, 16, 32), bottleneck=16,
                      decoder_channels=(16, 8, 8), mid_channels=8, head_channels=4)


def write_tiny_checkpoint(path: Path, resize_short_px: int, seed: int = 0) -> Path:
    """Save a seeded, untrained rgb-mode tiny OR-SLZNet whose Predictor works at `resize_short_px` (another
    `seed`: another, independently initialised model, e.g. an ensemble member)."""
    torch.manual_seed(seed)
    save_checkpoint(path, create_model("or-slznet", mode="rgb", **TINY_OR_SLZNET),
                    config={"data": {"resize_short_px": resize_short_px}})
    return path
