"""What `safeland train` needs for a `task: detect` config: the datasets and the validation pass.

Config data entries name a detection set and its split:
    data:
      full_frame_px: 640          # the detector's whole-frame input (long side); stored with the model
      crop_px: 320                # training crops
      train:
        - {set: cats_cars, root: detection/cats_cars, split: train, repeat: 1}
        - {set: sar_beaches, root: detection/sar_beaches, split: train, vflip: false}   # oblique: no vertical flip
        - {set: coco, json: my/instances.json, images: my/images}                   # any COCO file
        - {set: yolo, root: my/yolo_folder}  /  {set: visdrone, root: my/VisDrone2019-DET-val}
Validation scores the whole-frame pass with pycocotools; the monitor is `map50` (higher is better).
"""

from __future__ import annotations

from pathlib import Path

from safeland.errors import SafelandError

DETECT_DEFAULTS = {"full_frame_px": 640, "crop_px": 320}


def entry_samples(entry: dict, data_root: Path, split_default: str) -> list:
    """The `DetectionSample`s one config data entry names."""
    from safeland.training.datasets import detection as readers

    if not isinstance(entry, dict) or "set" not in entry:
        raise SafelandError(f"detection data entry {entry!r} needs a 'set' (one of: {', '.join(readers.SHARED_SETS)}, "
                            "coco, yolo, visdrone)")

    def resolve(key: str) -> Path:
        if not entry.get(key):
            raise SafelandError(f"detection data entry {entry!r} needs '{key}'")
        p = Path(entry[key])
        return p if p.is_absolute() else data_root / p

    name = entry["set"]
    split = entry.get("split", split_default)
    if name in readers.SHARED_SETS:
        samples = readers.shared_detection_samples(name, resolve("root"), split)
    elif name == "coco":
        samples = readers.read_coco(resolve("json"), resolve("images") if entry.get("images") else None)
    elif name == "yolo":
        samples = readers.read_yolo(resolve("root"), entry.get("names"))
    elif name == "visdrone":
        samples = readers.read_visdrone(resolve("root"))
    else:
        raise SafelandError(f"unknown detection set {name!r}; use one of: {', '.join(readers.SHARED_SETS)}, coco, "
                            "yolo, visdrone")
    if not samples:
        raise SafelandError(f"detection data entry {entry!r}: no images for split {split!r}")
    return samples


def build_train_set(cfg: dict, data_root: Path, n_classes: int):
    """A ConcatDataset of augmented crops over the config's data.train entries."""
    import torch.utils.data as tud

    from safeland.training.datasets.detection_dataset import DetectionTrainSet

    d = {**DETECT_DEFAULTS, **cfg["data"]}
    parts = []
    for i, e in enumerate(cfg["data"]["train"]):
        band = d.get("ground_band_m")
        ds = DetectionTrainSet(entry_samples(e, data_root, "train"), n_classes, crop_px=int(d["crop_px"]),
                               full_frame_px=int(d["full_frame_px"]), vflip=bool(e.get("vflip", True)),
                               augment=bool(d.get("augment", True)), seed=int(cfg["seed"]) + 1000 * i,
                               gsd_m=e.get("gsd_m"), ground_band_m=None if band is None else tuple(band))
        parts.extend([ds] * int(e.get("repeat", 1)))
    return tud.ConcatDataset(parts)


def build_val_sets(cfg: dict, data_root: Path) -> dict[str, list]:
    """Validation samples by entry name (set, or set + index when a set appears twice)."""
    out: dict[str, list] = {}
    for e in cfg["data"]["val"]:
        key = str(e.get("set"))
        if key in out:
            key = f"{key}{len(out)}"
        out[key] = entry_samples(e, data_root, "val")
    return out


def validate(model, val_sets: dict[str, list], *, full_frame_px: int, max_images: int | None = None) -> dict:
    """Whole-frame COCO scores of the model on each validation set and pooled over all of them.

    The monitor `map50` is the mean of the sets' mAP@50, so a large set does not drown a small one.
    """
    from safeland.dynamic.detect.detector import Detector
    from safeland.dynamic.detect.runners import TorchDetectorRunner
    from safeland.dynamic.detect.evaluate import evaluate_detector

    net = model.module if hasattr(model, "module") else model
    was_training = net.training
    detector = Detector(TorchDetectorRunner(net), net.classes, input_px=int(full_frame_px))
    per_set = {name: evaluate_detector(detector, samples, max_images=max_images) for name, samples in val_sets.items()}
    if was_training:
        net.train()
    maps = [s["map50"] for s in per_set.values()]
    return {"n_images": sum(s["n_images"] for s in per_set.values()), "map50": sum(maps) / len(maps),
            "map50_95": sum(s["map50_95"] for s in per_set.values()) / len(maps),
            "sets": {k: {"map50": v["map50"], "map50_95": v["map50_95"], "per_class": v["per_class"]}
                     for k, v in per_set.items()}}
