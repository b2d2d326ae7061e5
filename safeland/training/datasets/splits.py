"""Deterministic train / val / test splits.

Schemes (see docs/datasets.md for the resulting assignment of the shared data):
- "sequence" (default): whole sequences / flights / id blocks go to one split, so correlated consecutive
  frames never straddle train and test. Readers with a fixed table use it (AeroScapes' four shared
  sequences, Semantic Drone id blocks); otherwise `hashed_group_split` orders the groups by a hash of
  their name and fills test, then val, up to 10 % of the frames each.
- "random": the thesis' random 80/10/10 frame split with `seed` (frames of one video leak across splits).
- "official": the dataset's own lists (AeroScapes ImageSets trn/val, UAVid uavid_train/uavid_val).
- "fold:F/N": cross-validation over whole groups (the "sequence" scheme's units): the groups, ordered by a hash
  of their name, are dealt into N folds; fold F is test, fold F+1 (mod N) val, the rest train. Running F = 0 ..
  N-1 tests every group once, for data too small for one held-out split to settle a comparison.
"""

from __future__ import annotations

import hashlib
from typing import Callable

import numpy as np

from safeland.errors import SafelandError

SPLITS = ("train", "val", "test")
SCHEMES = ("sequence", "random", "official")
TEST_FRACTION = 0.10
VAL_FRACTION = 0.10


def _stable_hash(text: str) -> int:
    # sha1, not hash(): Python salts str hashes per process, splits must not change between runs.
    return int.from_bytes(hashlib.sha1(text.encode("utf-8")).digest()[:8], "big")


def hashed_group_split(samples, key: Callable | None = None, test_fraction: float = TEST_FRACTION,
                       val_fraction: float = VAL_FRACTION) -> dict[str, str]:
    """Assign whole groups to splits: group -> "train" | "val" | "test".

    Groups are taken in the order of a stable hash of their name; test is filled until it holds at least
    `test_fraction` of the frames, then val until `val_fraction`, the rest is train. With three or more
    groups, val and test each get at least one group; with fewer, everything is train.
    """
    key = key or (lambda s: s.sequence or s.id)
    counts: dict[str, int] = {}
    for s in samples:
        g = key(s)
        counts[g] = counts.get(g, 0) + 1
    total = sum(counts.values())
    order = sorted(counts, key=lambda g: (_stable_hash(g), g))
    table = {g: "train" for g in order}
    if len(order) < 3:
        return table
    i = 0
    for split, frac in (("test", test_fraction), ("val", val_fraction)):
        n = 0
        while i < len(order) - 1 and (n == 0 or n < frac * total):
            table[order[i]] = split
            n += counts[order[i]]
            i += 1
    return table


def parse_fold(scheme: str) -> tuple[int, int]:
    """'fold:F/N' -> (F, N), with 0 <= F < N and N >= 3 (test, val and train each need a fold)."""
    try:
        f, n = (int(x) for x in scheme[len("fold:"):].split("/"))
    except ValueError:
        f, n = -1, 0
    if not (n >= 3 and 0 <= f < n):
        raise SafelandError(f"split scheme {scheme!r}: write fold:F/N with N >= 3 folds and 0 <= F < N, e.g. fold:0/5")
    return f, n


def group_fold_split(samples, fold: int, folds: int, key: Callable | None = None) -> dict[str, str]:
    """group -> split for cross-validation fold `fold` of `folds` (see the module docstring)."""
    key = key or (lambda s: s.sequence or s.id)
    order = sorted({key(s) for s in samples}, key=lambda g: (_stable_hash(g), g))
    if len(order) < folds:
        raise SafelandError(f"split scheme fold:{fold}/{folds}: only {len(order)} groups to deal into {folds} folds")
    return {g: "test" if i % folds == fold else "val" if i % folds == (fold + 1) % folds else "train"
            for i, g in enumerate(order)}


def random_split(samples, seed: int = 0, fractions=(0.8, 0.1, 0.1)) -> dict[str, str]:
    """The thesis' random frame split: sample id -> split, 80/10/10 of a seeded permutation."""
    ids = sorted(s.id for s in samples)
    perm = np.random.default_rng(seed).permutation(len(ids))
    n_train = int(round(fractions[0] * len(ids)))
    n_val = int(round(fractions[1] * len(ids)))
    out = {}
    for rank, idx in enumerate(perm):
        out[ids[idx]] = "train" if rank < n_train else "val" if rank < n_train + n_val else "test"
    return out


def split_samples(reader, split: str = "all", scheme: str = "sequence", seed: int = 0) -> list:
    """The samples of `reader` in `split` under `scheme` (see the module docstring)."""
    if split not in SPLITS + ("all",):
        raise SafelandError(f"split must be one of train, val, test, all; got '{split}'")
    if scheme not in SCHEMES and not scheme.startswith("fold:"):
        raise SafelandError(f"split scheme must be one of {', '.join(SCHEMES)} or fold:F/N; got '{scheme}'")
    fold = parse_fold(scheme) if scheme.startswith("fold:") else None
    samples = reader.all_samples()
    if split == "all":
        return samples
    if fold is not None:
        table = group_fold_split(samples, *fold, key=reader.group_of)
        return [s for s in samples if table[reader.group_of(s)] == split]
    if scheme == "sequence":
        return [s for s in samples if reader.split_of(s) == split]
    if scheme == "random":
        table = random_split(samples, seed=seed)
        return [s for s in samples if table[s.id] == split]
    chosen = [(s, reader.official_split(s)) for s in samples]
    if all(sp is None for _, sp in chosen):
        raise SafelandError(f"the {reader.name} layout at {reader.root} has no official split lists; "
                            "use scheme 'sequence' or 'random'")
    return [s for s, sp in chosen if sp == split]
