"""The image datasets of a safety or detector config: readers mixed with their label maps, epoch order, batches."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError

def data_root(cfg: dict) -> Path:
    """Folder holding the datasets: data.root, else $SAFELAND_DATA, else ../shared/data."""
    root = cfg["data"].get("root") or os.environ.get("SAFELAND_DATA") or "../shared/data"
    return Path(root)


def build_dataset(cfg: dict, entries: list[dict], *, training: bool, with_dfi: bool, seed_offset: int = 0):
    """A torch ConcatDataset over the config entries (each: dataset, root, split, label_map, repeat).

    Training sets use random crops, augmentation and haze from the config; validation sets are resized only.
    """
    import torch.utils.data as tud

    from safeland.training.datasets import SafetyDataset, create_reader
    from safeland.labels import get_label_map

    d = cfg["data"]
    parts = []
    for i, e in enumerate(entries):
        if "dataset" not in e:
            raise SafelandError(f"data entry {e!r} needs a 'dataset' name (e.g. aeroscapes)")
        root = Path(e.get("root") or e["dataset"])
        if not root.is_absolute():
            root = data_root(cfg) / root
        samples = create_reader(e["dataset"], root).samples(e.get("split", "train"),
                                                            scheme=e.get("scheme", "sequence"))
        if not samples:
            raise SafelandError(f"{root}: no samples for split {e.get('split', 'train')!r} of {e['dataset']}")
        label_map = get_label_map(e.get("label_map") or e["dataset"])
        resize = e.get("resize_px") or d.get("resize_px")
        if resize is None and d.get("resize_short_px"):
            resize = short_side_size(samples[0].image_path, int(d["resize_short_px"]))
        ds = SafetyDataset(
            samples, label_map, levels=d["levels"], target=d["target"] if training else "ranks",
            with_dfi=with_dfi, crop_px=d["crop_px"] if training else None, resize_px=resize,
            augment=bool(d["augment"]) and training, haze_fraction=float(e.get("haze_fraction", d["haze_fraction"]))
            if training else float(e.get("haze_fraction", 0.0)),
            margin_px=int(e.get("margin_px", d["margin_px"])),
            margin_sigma_px=float(e.get("margin_sigma_px", d["margin_sigma_px"])) if training else 0.0,
            seed=int(cfg["seed"]) + 1000 * i + seed_offset,
            ground_scale=e.get("ground_scale", d.get("ground_scale")) if training else None)
        parts.extend([ds] * int(e.get("repeat", 1)))
    return tud.ConcatDataset(parts)


def short_side_size(image_path, short_px: int) -> tuple[int, int]:
    """(h, w) that gives an image of this file a short side of `short_px` (aspect kept, rounded to 8 px)."""
    from PIL import Image

    try:
        with Image.open(image_path) as im:
            w, h = im.size
    except OSError as exc:
        raise SafelandError(f"{image_path}: cannot read the image size ({exc})") from None
    s = short_px / min(h, w)
    return max(8, int(round(h * s / 8)) * 8), max(8, int(round(w * s / 8)) * 8)


def set_epoch(dataset, epoch: int) -> None:
    """Tell every part of a (Concat)Dataset which epoch runs (their augmentation streams depend on it)."""
    for ds in getattr(dataset, "datasets", [dataset]):
        if hasattr(ds, "set_epoch"):
            ds.set_epoch(epoch)


def collate(items: list[dict]) -> dict:
    """Stack sample dicts; tensors are stacked, other values (ids) kept as lists."""
    import torch

    out: dict = {}
    for k in items[0]:
        vals = [it[k] for it in items]
        if isinstance(vals[0], torch.Tensor):
            out[k] = torch.stack(vals)
        elif isinstance(vals[0], np.ndarray):
            out[k] = torch.stack([torch.from_numpy(np.ascontiguousarray(v)) for v in vals])
        else:
            out[k] = vals
    return out


def epoch_order(n: int, seed: int, epoch: int) -> np.ndarray:
    """The sample order of one epoch: a permutation that depends only on (seed, epoch)."""
    return np.random.default_rng([int(seed), int(epoch)]).permutation(n)


def pad_to_multiple(x, multiple: int = 32):
    """Pad a (B,C,H,W) tensor on the bottom/right by reflection to multiples of `multiple`."""
    import torch.nn.functional as F

    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph == 0 and pw == 0:
        return x
    mode = "reflect" if (ph < h and pw < w) else "replicate"
    return F.pad(x, (0, pw, 0, ph), mode=mode)
