"""Dataset readers, splits, the torch `SafetyDataset`, augmentation and the haze model.

    reader = create_reader("aeroscapes", "/data/aeroscapes")      # or "auto"
    train = SafetyDataset(reader.samples("train"), "aeroscapes-train", resize_px=512, augment=True)

Torch is imported only by `SafetyDataset` / `concat_datasets` users (lazily), so readers stay light.

May import: the base modules, `labels`, `sim`, `models`, `static` (the DFI cues) and `dynamic`.
"""

from safeland.training.datasets.readers import (
    READERS,
    AeroScapesReader,
    FolderReader,
    MidAirReader,
    Reader,
    Sample,
    SemanticDroneReader,
    UAVidReader,
    VALIDReader,
    create_reader,
    detect_reader,
)
from safeland.training.datasets.splits import SCHEMES, SPLITS, hashed_group_split, random_split, split_samples

__all__ = [
    "READERS", "Reader", "Sample", "AeroScapesReader", "SemanticDroneReader", "MidAirReader", "UAVidReader",
    "VALIDReader", "FolderReader", "create_reader", "detect_reader", "SPLITS", "SCHEMES", "hashed_group_split",
    "random_split", "split_samples", "SafetyDataset", "apply_haze", "concat_datasets", "load_depth_m",
]


def __getattr__(name):  # lazy: keeps `import safeland.training.datasets` free of torch
    if name in ("SafetyDataset", "apply_haze", "concat_datasets", "load_depth_m", "read_float16_png"):
        from safeland.training.datasets import torch_dataset
        return getattr(torch_dataset, name)
    raise AttributeError(f"module 'safeland.training.datasets' has no attribute {name!r}")
