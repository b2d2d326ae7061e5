"""One readable training loop for every safety model, driven by a YAML config.

    safeland train configs/default.yaml --set train.epochs=3 --set out_dir=runs/try
    safeland train configs/default.yaml --resume            # continue runs/<...>/last.pt after an interruption
    torchrun --nproc_per_node 2 -m safeland train CONFIG    # data-parallel (gloo on CPU, nccl on GPUs)

The config (see `DEFAULT_CONFIG` and configs/default.yaml) names the model, the loss, the datasets (mixed
from several readers, each with its own label map) and the optimiser. Each epoch visits a seeded
permutation of the training samples; the permutation depends only on (seed, epoch), so a resumed run
replays the same order and skips the batches already done. `last.pt` (model, optimiser, scheduler,
epoch/step, RNG states) is written atomically every `train.ckpt_every_steps` steps and at the end of each
epoch; `best.pt` whenever the validation monitor improves. Both are ordinary safeland checkpoints that
`safeland.models.load_model` rebuilds; `last.pt` carries the resume state in its `extra` entry.

Determinism: with `num_workers: 0` a resumed run continues with the RNG states saved at the checkpoint and
reproduces the uninterrupted run (tested). With workers, each worker is seeded from (seed, epoch, rank, worker),
so runs are repeatable too, but a resume restarts the augmentation streams of the interrupted epoch.
"""

from __future__ import annotations

import copy
import json
import math
import os
import random
import time
from pathlib import Path

import numpy as np
import yaml

from safeland.errors import SafelandError, one_line
from safeland.io import atomic_path, deep_merge, ensure_out_dir, read_yaml_config

DEFAULT_CONFIG: dict = {
    "task": "safety",  # "safety" (safety maps) or "detect" (people and vehicles; see safeland.detect.training)
    "seed": 0,
    "out_dir": "runs/default",
    "model": {"name": "or-slznet", "kwargs": {}},
    "loss": {"kwargs": {}},
    "data": {
        "root": None,  # folder that holds the datasets; None = $SAFELAND_DATA or ../shared/data
        "levels": 5,
        "target": "ranks",  # "ranks" (ordinal / classes) or "scores" (regression)
        "resize_short_px": None,  # resize every image so its short side is this many px (aspect kept)
        "resize_px": None,  # or a fixed [h, w] for every image (an entry may set its own); None = native
        "crop_px": None,  # random square crops for training, None = whole (resized) images
        "augment": True,
        "margin_px": 0,  # Ch. 4 band around very unsafe pixels (ranks and scores)
        "margin_sigma_px": 0,  # Ch. 3 Gaussian margin, std in original mask pixels (target "scores" only)
        "haze_fraction": 0.0,
        "train": [],  # list of {dataset, root, split, scheme, label_map, repeat}
        "val": [],
    },
    "train": {
        "epochs": 10,
        "batch_size": 8,
        "optimizer": "adamw",  # adam | adamw
        "lr": 5.0e-4,
        "weight_decay": 1.0e-4,
        "plateau": {"factor": 0.1, "patience": 4, "min_lr": 1.0e-7},  # thesis Ch. 3
        "monitor": "miou",  # validation key; higher is better (mIoU) unless it ends in "loss"/"mse"/"amse"
        "num_workers": 0,
        "steps_per_epoch": None,  # None = one pass over the training samples
        "ckpt_every_steps": 50,
        "threads": None,  # torch intra-op threads; None = leave torch's default
        "max_time_min": None,  # stop cleanly (checkpoints kept) once this wall time is used
        "grad_clip": 5.0,
        # Parameter-name prefixes to freeze (e.g. the ImageNet encoder's high-resolution stem and first
        # blocks, whose depthwise-conv backward dominates a CPU step while changing little when fine-tuned).
        "freeze": [],
        "save_half_best": False,  # also write best_fp16.pt (the shipped format)
        # Fine-tuning: start from this checkpoint's weights ("default" = the shipped model) instead of the
        # model's own initialisation. Its architecture must equal `model` (same name and kwargs shape).
        "init_from": None,
    },
    "val": {"every_epochs": 1, "max_images": None},
}


# ----------------------------------------------------------------------------------------------- config

# Every numeric setting: (lowest, highest, integer?, None allowed?); a lowest in a 1-tuple is exclusive.
SETTING_RANGES = {
    "seed": (0, 2 ** 32 - 1, True, False),
    "data.levels": (3, 5, True, False),
    "data.resize_short_px": (32, None, True, True),
    "data.crop_px": (32, None, True, True),
    "data.full_frame_px": (32, None, True, True),  # task: detect
    "data.margin_px": (0, None, False, False),
    "data.margin_sigma_px": (0, None, False, False),
    "data.haze_fraction": (0, 1, False, False),
    "train.epochs": (1, None, True, False),
    "train.batch_size": (1, None, True, False),
    "train.lr": (0, None, False, False),  # 0: the weights stay as loaded (e.g. to check a fine-tuning start)
    "train.weight_decay": (0, None, False, False),
    "train.plateau.factor": ((0,), 1, False, False),
    "train.plateau.patience": (0, None, True, False),
    "train.plateau.min_lr": (0, None, False, False),
    "train.num_workers": (0, None, True, False),
    "train.steps_per_epoch": (1, None, True, True),
    "train.ckpt_every_steps": (1, None, True, True),
    "train.threads": (1, None, True, True),
    "train.max_time_min": ((0,), None, False, True),
    "train.grad_clip": ((0,), None, False, True),
    "val.every_epochs": (1, None, True, False),
    "val.max_images": (1, None, True, True),
}


def check_settings(cfg: dict, ranges: dict, source: str = "") -> None:
    """Raise one SafelandError naming the first setting of `ranges` (dotted keys) that is not a finite number
    in its range (a bool is not a number; a missing key is not checked)."""
    import math

    for key, (lo, hi, integer, optional) in ranges.items():
        node = cfg
        for part in key.split("."):
            node = node.get(part, KeyError) if isinstance(node, dict) else KeyError
        if node is KeyError or (node is None and optional):
            continue
        lo_open = isinstance(lo, tuple)
        lo = lo[0] if lo_open else lo
        kind = "an integer" if integer else "a number"
        want = f"{kind} {'>' if lo_open else '>='} {lo:g}" + ("" if hi is None else f" and <= {hi:g}")
        ok = (isinstance(node, int) if integer else isinstance(node, (int, float))) and not isinstance(node, bool)
        ok = ok and math.isfinite(node) and (node > lo if lo_open else node >= lo) and (hi is None or node <= hi)
        if not ok:
            raise SafelandError(f"{source}{key} must be {want}{' (or null)' if optional else ''}, got {node!r}; "
                                "fix the config or its --set")

def apply_overrides(config: dict, overrides: list[str] | None) -> dict:
    """Apply `key.sub=value` overrides (values parsed as YAML: numbers, booleans, lists, null)."""
    config = copy.deepcopy(config)
    for item in overrides or []:
        if "=" not in item:
            raise SafelandError(f"--set {item!r}: expected KEY=VALUE, e.g. --set train.epochs=3")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise SafelandError(f"--set {item!r}: the value is not valid YAML") from None
        node = config
        parts = key.strip().split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                node[p] = {}
            node = node[p]
        node[parts[-1]] = value
    return config


def load_config(path: str | os.PathLike | None, overrides: list[str] | None = None) -> dict:
    """Read a YAML config, merge it over `DEFAULT_CONFIG`, apply overrides, check the main keys."""
    user = {} if path is None else read_yaml_config(path, "configs/default.yaml", "model, data, train")
    source = "the config" if path is None else str(path)
    for section, value in user.items():
        if isinstance(DEFAULT_CONFIG.get(section), dict) and not isinstance(value, dict):
            raise SafelandError(f"{source}: '{section}' must be a mapping of settings, got {one_line(value, 40)!r}")
    cfg = apply_overrides(deep_merge(DEFAULT_CONFIG, user), overrides)
    if cfg.get("task") not in ("safety", "detect"):
        raise SafelandError(f"{source}: task must be 'safety' or 'detect', got {cfg.get('task')!r}")
    entries = cfg["data"].get("train")
    if not entries:
        raise SafelandError(f"{source} lists no training data: add entries under data.train")
    for key in ("train", "val"):
        entries = cfg["data"].get(key) or []
        if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
            raise SafelandError(f"{source}: data.{key} must be a list of {{dataset, root, ...}} entries")
    check_settings(cfg, SETTING_RANGES, source=f"{source}: ")
    sigmas = [cfg["data"]["margin_sigma_px"]] + [e.get("margin_sigma_px", 0) for e in cfg["data"]["train"]]
    if any(sg for sg in sigmas) and cfg["data"]["target"] != "scores":
        raise SafelandError("data.margin_sigma_px (the Ch. 3 Gaussian margin) applies to score targets only: "
                            "set data.target: scores (a regression model) or use data.margin_px for ranks")
    return cfg


def data_root(cfg: dict) -> Path:
    """Folder holding the datasets: data.root, else $SAFELAND_DATA, else ../shared/data."""
    root = cfg["data"].get("root") or os.environ.get("SAFELAND_DATA") or "../shared/data"
    return Path(root)


# ------------------------------------------------------------------------------------------------ data

def build_dataset(cfg: dict, entries: list[dict], *, training: bool, with_dfi: bool, seed_offset: int = 0):
    """A torch ConcatDataset over the config entries (each: dataset, root, split, label_map, repeat).

    Training sets use random crops, augmentation and haze from the config; validation sets are resized only.
    """
    import torch.utils.data as tud

    from safeland.datasets import SafetyDataset, create_reader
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
            seed=int(cfg["seed"]) + 1000 * i + seed_offset)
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


def _set_epoch(dataset, epoch: int) -> None:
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


# ---------------------------------------------------------------------------------------------- helpers

def _dist_info() -> tuple[int, int, int]:
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)), int(os.environ.get("LOCAL_RANK", 0))


def _rng_state() -> dict:
    """RNG states as plain values + tensors, so that checkpoints stay loadable with weights_only=True."""
    import torch

    version, internal, gauss = random.getstate()
    name, keys, pos, has_gauss, cached = np.random.get_state()
    return {"python": [version, list(internal), gauss],
            "numpy": [name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)],
            "torch": torch.get_rng_state()}


def _set_rng_state(state: dict) -> None:
    import torch

    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(state["torch"])


def _seed_all(seed: int) -> None:
    import torch

    random.seed(seed)
    np.random.seed(seed % (2 ** 32))
    torch.manual_seed(seed)


def _worker_init(seed: int):
    def init(worker_id: int) -> None:
        s = (seed * 7919 + worker_id) % (2 ** 32)
        random.seed(s)
        np.random.seed(s)
    return init


def _better(monitor: str, new: float, old: float | None) -> bool:
    if new is None or (isinstance(new, float) and math.isnan(new)):
        return False
    if old is None:
        return True
    lower = monitor.endswith(("loss", "mse", "amse", "mae"))
    return new < old if lower else new > old


def _monitor_value(metrics: dict, monitor: str) -> float | None:
    if monitor in metrics:
        return metrics[monitor]
    if monitor.startswith("amse_"):
        return metrics["amse"].get(monitor[5:])
    raise SafelandError(f"train.monitor {monitor!r} is not a validation metric; use miou, acc, dice, mse or loss")


def validate(model, dataset, *, device, max_images: int | None = None, rank: int = 0, world: int = 1,
             levels: int = 5) -> dict:
    """Run a model over a validation dataset (whole images, padded to /32); pooled rank metrics.

    Each process evaluates its share (every world-th image); confusion matrices are summed across processes.
    """
    import torch

    from safeland.metrics import RankAccumulator
    from safeland.models import decode

    acc = RankAccumulator(levels=levels)
    net = model.module if hasattr(model, "module") else model
    was_training = net.training
    net.eval()
    n = len(dataset) if max_images is None else min(len(dataset), int(max_images))
    with torch.no_grad():
        for i in range(rank, n, world):
            item = dataset[i]
            image = item["image"][None].to(device)
            h, w = image.shape[-2:]
            dfi = item["dfi"][None].to(device) if net.input_mode != "rgb" else None
            out = net(pad_to_multiple(image), None if dfi is None else pad_to_multiple(dfi))
            score, ranks, _ = decode(net.output_kind, out, levels=levels)
            gt = item["ranks"].numpy() if hasattr(item["ranks"], "numpy") else np.asarray(item["ranks"])
            acc.update(ranks[0, :h, :w].cpu().numpy(), gt)
    if world > 1:
        import torch.distributed as dist

        t = torch.from_numpy(np.concatenate([acc.cm.ravel(), [acc.n_images]])).to(torch.float64)
        dist.all_reduce(t)
        acc.cm = t[:-1].numpy().astype(np.int64).reshape(levels, levels)
        acc.n_images = int(t[-1])
    if was_training:
        net.train()
    return acc.compute()


# ------------------------------------------------------------------------------------------------ loop

def init_weights(model, path, name: str) -> None:
    """Load a checkpoint's weights into a freshly built `model` (fine-tuning); one-sentence errors."""
    from safeland.models.checkpoint import load_weights, read_checkpoint

    ckpt = read_checkpoint(path)
    spec_name = (ckpt.get("spec") or {}).get("name")
    if spec_name != name:
        raise SafelandError(f"train.init_from {path}: holds a '{spec_name}' model but model.name is '{name}'; "
                            "fine-tune with the same architecture")
    load_weights(model, ckpt, f"train.init_from {path}: its weights do not fit model.kwargs (copy "
                              "them from that checkpoint's config)")


def train(cfg: dict, *, resume: bool = False, stop_after_steps: int | None = None, quiet: bool = False,
          overwrite: bool = False) -> dict:
    """Train a model as the config says; returns a summary (best metric, steps, paths).

    Args:
        cfg: a config from `load_config`.
        resume: continue from `<out_dir>/last.pt` (model, optimiser, scheduler, epoch/step, RNG states).
        stop_after_steps: stop (as if killed) right after this global step has been checkpointed; used by
            tests to simulate an interruption mid-epoch.
        quiet: no progress bars.
        overwrite: start afresh in an `out_dir` that already holds a run (its checkpoints are replaced);
            without it (and without `resume`) such a folder is refused, so no trained model is lost unasked.
    """
    import torch
    import torch.distributed as dist
    from tqdm import tqdm

    from safeland.io import refuse_earlier_run
    from safeland.models import create_loss, create_model, save_checkpoint

    rank, world, local_rank = _dist_info()
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend=backend)
    device = torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    tc = cfg["train"]
    if tc.get("threads"):
        torch.set_num_threads(int(tc["threads"]))
    out_dir = Path(cfg["out_dir"])
    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"
    refuse_earlier_run(out_dir, ("last.pt", "best.pt"), resume=resume, overwrite=overwrite)
    is_main = rank == 0

    seed = int(cfg["seed"])
    _seed_all(seed)
    model = create_model(cfg["model"]["name"], **(cfg["model"].get("kwargs") or {})).to(device)
    if tc.get("init_from") and not resume:  # on resume, last.pt already holds the fine-tuned weights
        init_weights(model, tc["init_from"], cfg["model"]["name"])
    loss_fn = create_loss(model.output_kind, **(cfg["loss"].get("kwargs") or {}))
    with_dfi = model.input_mode != "rgb"
    detect = cfg["task"] == "detect"
    if detect != (model.output_kind == "detections"):
        raise SafelandError(f"task {cfg['task']!r} does not fit model {cfg['model']['name']!r}: use task: detect "
                            "with a detector (centernet) and task: safety with a safety model")
    if detect:
        from safeland.detect import training as detect_training

        train_ds = detect_training.build_train_set(cfg, data_root(cfg), len(model.classes))
        val_ds = detect_training.build_val_sets(cfg, data_root(cfg)) if cfg["data"]["val"] else None
    else:
        train_ds = build_dataset(cfg, cfg["data"]["train"], training=True, with_dfi=with_dfi)
        val_ds = build_dataset(cfg, cfg["data"]["val"], training=False, with_dfi=with_dfi) if cfg["data"]["val"] \
            else None

    frozen = tuple(tc.get("freeze") or ())
    if frozen:
        hit = 0
        for name, p in model.named_parameters():
            if name.startswith(frozen):
                p.requires_grad_(False)
                hit += 1
        if hit == 0:
            raise SafelandError(f"train.freeze {list(frozen)} matches no parameter name of {cfg['model']['name']}")
    params = [p for p in model.parameters() if p.requires_grad]
    opt_cls = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}.get(str(tc["optimizer"]).lower())
    if opt_cls is None:
        raise SafelandError(f"train.optimizer {tc['optimizer']!r} is unknown; use adam or adamw")
    optimizer = opt_cls(params, lr=float(tc["lr"]), weight_decay=float(tc["weight_decay"]))
    monitor = tc["monitor"]
    lower_better = monitor.endswith(("loss", "mse", "amse", "mae"))
    pc = tc["plateau"]
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, mode="min" if lower_better else "max", factor=float(pc["factor"]),
        patience=int(pc["patience"]), min_lr=float(pc["min_lr"]))

    bs = int(tc["batch_size"])
    n_batches = len(train_ds) // (bs * world)
    if n_batches == 0:
        raise SafelandError(f"train.batch_size {bs} x {world} processes exceeds the {len(train_ds)} training samples")
    if tc.get("steps_per_epoch"):
        n_batches = int(tc["steps_per_epoch"])
    start_epoch, start_batch, step = 0, 0, 0
    best, history = None, []
    resumed_loss = (0.0, 0)
    if resume:
        if not last_path.is_file():
            raise SafelandError(f"--resume: {last_path} does not exist; run without --resume to start training")
        from safeland.models import read_checkpoint

        state = read_checkpoint(last_path)
        ts = (state.get("extra") or {}).get("train_state")
        if ts is None:
            raise SafelandError(f"{last_path}: holds no training state to resume from")
        model.load_state_dict(state["state_dict"])
        optimizer.load_state_dict(ts["optimizer"])
        scheduler.load_state_dict(ts["scheduler"])
        start_epoch, start_batch, step = ts["epoch"], ts["batch"], ts["step"]
        best, history = ts["best"], ts["history"]
        # the loss summed over the interrupted epoch's steps so far, so that its log line covers all of them
        resumed_loss = tuple(ts.get("epoch_loss") or (0.0, 0))
        _set_rng_state(ts["rng"][rank] if isinstance(ts["rng"], list) and rank < len(ts["rng"]) else ts["rng"])

    if is_main:  # only now: a config that fails above (data, model, freeze, resume) leaves no run folder
        ensure_out_dir(out_dir)  # also removes the temporary checkpoints of a killed run
        with atomic_path(out_dir / "config.yaml") as tmp:
            tmp.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[local_rank] if device.type == "cuda" else None)
    t_start = time.time()
    max_time_s = float(tc["max_time_min"]) * 60 if tc.get("max_time_min") else None

    def save_last(epoch: int, batch: int) -> None:
        rng = _rng_state()
        if world > 1:
            gathered = [None] * world
            dist.all_gather_object(gathered, rng)
            rng = gathered
        if not is_main:
            return
        ts = {"optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "epoch": epoch,
              "batch": batch, "step": step, "best": best, "history": history, "rng": rng, "world_size": world,
              "epoch_loss": [run_loss, n_loss]}
        save_checkpoint(last_path, model, config=cfg, metrics=history[-1] if history else None,
                        extra={"train_state": ts})

    stopped = False
    log_path = out_dir / "log.jsonl"
    for epoch in range(start_epoch, int(tc["epochs"])):
        _set_epoch(train_ds, epoch)
        order = epoch_order(len(train_ds), seed, epoch)
        if n_batches * bs * world > len(order):  # steps_per_epoch longer than one pass: repeat the permutation
            order = np.tile(order, math.ceil(n_batches * bs * world / len(order)))
        first = start_batch if epoch == start_epoch else 0
        mine = order[: n_batches * bs * world].reshape(n_batches, world, bs)[:, rank]
        sampler = [list(map(int, b)) for b in mine[first:]]
        loader = torch.utils.data.DataLoader(
            train_ds, batch_sampler=sampler, collate_fn=collate, num_workers=int(tc["num_workers"]),
            # An own generator: creating the iterator must not draw from the global RNG, or a resumed epoch
            # (one iterator more) would diverge from the uninterrupted run.
            generator=torch.Generator().manual_seed(seed + epoch),
            worker_init_fn=_worker_init(seed + 100003 * epoch + 17 * rank) if int(tc["num_workers"]) else None)
        net.train()
        bar = tqdm(loader, total=n_batches, initial=first, desc=f"epoch {epoch + 1}/{tc['epochs']}",
                   disable=quiet or not is_main, dynamic_ncols=True, unit="step")
        run_loss, n_loss = resumed_loss if first > 0 else (0.0, 0)
        for bi, batch in enumerate(bar, start=first):
            batch = {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
            outputs = net(batch["image"], batch.get("dfi") if with_dfi else None)
            loss, logs = loss_fn(outputs, batch)
            if not torch.isfinite(loss):
                raise SafelandError(f"the training loss became {loss.item()} at step {step}; lower train.lr")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if tc.get("grad_clip"):
                torch.nn.utils.clip_grad_norm_(params, float(tc["grad_clip"]))
            optimizer.step()
            step += 1
            run_loss += float(loss.item())
            n_loss += 1
            bar.set_postfix(loss=f"{run_loss / n_loss:.4f}", lr=f"{optimizer.param_groups[0]['lr']:.1e}")
            timed_out = max_time_s is not None and time.time() - t_start > max_time_s
            if (tc.get("ckpt_every_steps") and step % int(tc["ckpt_every_steps"]) == 0) or \
                    (stop_after_steps is not None and step >= stop_after_steps):
                save_last(epoch, bi + 1)
            if stop_after_steps is not None and step >= stop_after_steps:
                stopped = True
                break
            if world > 1 and max_time_s is not None:  # every process must agree to stop
                flag = torch.tensor([1.0 if timed_out else 0.0])
                dist.all_reduce(flag, op=dist.ReduceOp.MAX)
                timed_out = bool(flag.item())
            if timed_out:
                save_last(epoch, bi + 1)
                stopped = True
                break
        bar.close()
        if stopped and stop_after_steps is not None:
            break
        record = {"epoch": epoch + 1, "step": step, "train_loss": run_loss / max(n_loss, 1),
                  "lr": optimizer.param_groups[0]["lr"], "time_s": round(time.time() - t_start, 1)}
        if val_ds is not None and ((epoch + 1) % int(cfg["val"]["every_epochs"]) == 0 or stopped
                                   or epoch + 1 == int(tc["epochs"])):
            if detect:  # every process scores the whole validation set (COCO AP does not split into sums)
                vm = detect_training.validate(net, val_ds, full_frame_px=int(cfg["data"].get(
                    "full_frame_px", detect_training.DETECT_DEFAULTS["full_frame_px"])),
                    max_images=cfg["val"]["max_images"])
                record["val"] = vm
            else:
                vm = validate(net, val_ds, device=device, max_images=cfg["val"]["max_images"], rank=rank,
                              world=world, levels=model.levels)
                record["val"] = {k: vm[k] for k in ("n_images", "miou", "acc", "dice", "mse", "amse")}
            value = _monitor_value(vm, monitor)
            scheduler.step(value)
            if _better(monitor, value, best):
                best = value
                if is_main:
                    save_checkpoint(best_path, model, config=cfg, metrics=record)
                    if tc.get("save_half_best"):
                        save_checkpoint(out_dir / "best_fp16.pt", model, config=cfg, metrics=record, half=True)
        history.append(record)
        if is_main:
            # rewritten whole from the history: a resumed run neither repeats nor half-writes a line
            with atomic_path(log_path) as tmp:
                tmp.write_text("".join(json.dumps(r) + "\n" for r in history), encoding="utf-8")
            if not quiet:
                v = record.get("val")
                if v and detect:
                    summary = f", val mAP@50 {v['map50']:.3f} (" + ", ".join(
                        f"{k} {s['map50']:.3f}" for k, s in v["sets"].items()) + ")"
                elif v:
                    summary = f", val mIoU {v['miou']:.3f} acc {v['acc']:.3f} VU-AMSE {v['amse']['very_unsafe']}"
                tqdm.write(f"epoch {epoch + 1}: train loss {record['train_loss']:.4f}" + (summary if v else ""))
        if stopped:  # out of time mid-epoch: last.pt already points at the next batch of this epoch
            break
        save_last(epoch + 1, 0)
    if val_ds is None and is_main:  # nothing to select on: the last weights are the best we know
        save_checkpoint(best_path, model, config=cfg, metrics=history[-1] if history else None)
    if world > 1:
        dist.barrier()
    return {"best": best, "monitor": monitor, "steps": step, "epochs_done": len(history), "stopped": stopped,
            "last": str(last_path), "best_path": str(best_path), "world_size": world, "history": history}
