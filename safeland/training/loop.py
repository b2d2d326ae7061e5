"""The training loop of the image models (task: safety and task: detect) behind `safeland.training.train.train`.

`Run` holds one run's model, data, optimiser and the state its checkpoints carry; `train.train` drives it epoch
by epoch. Each epoch visits the seeded permutation `train.epoch_order`; `last.pt` keeps the resume state in its
`extra.train_state` (see the module docstring of `safeland.training.train`).
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError
from safeland.machine import cap_threads
from safeland.training.data import build_dataset, collate, data_root, epoch_order, pad_to_multiple, set_epoch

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


def lower_is_better(monitor: str) -> bool:
    """Errors (mse, mae, the AMSE of a rank: amse_very_unsafe, ...) are minimised, scores (miou, map50) not."""
    return monitor.endswith(("loss", "mse", "amse", "mae")) or monitor.startswith("amse_")


def _better(monitor: str, new: float, old: float | None) -> bool:
    if new is None or (isinstance(new, float) and math.isnan(new)):
        return False
    if old is None:
        return True
    return new < old if lower_is_better(monitor) else new > old


def _monitor_value(metrics: dict, monitor: str) -> float | None:
    if monitor.startswith("amse_"):
        return metrics["amse"].get(monitor[5:])
    if monitor in metrics:
        return metrics[monitor]
    raise SafelandError(f"train.monitor {monitor!r} is not a validation metric; use miou, acc, dice, mse, mae or "
                        "amse_<rank> (map50 or map50_95 for a detector)")


def finite_weights(model) -> bool:
    """Whether every floating-point weight and buffer of `model` is finite (no NaN, no infinity)."""
    import torch

    return all(bool(torch.isfinite(t).all()) for t in model.state_dict().values() if t.is_floating_point())


def validate(model, dataset, *, device, max_images: int | None = None, rank: int = 0, world: int = 1,
             levels: int = 5) -> dict:
    """Run a model over a validation dataset (whole images, padded to /32); pooled rank metrics.

    Each process evaluates its share (every world-th image); confusion matrices are summed across processes.
    """
    import torch

    from safeland.metrics import RankAccumulator
    from safeland.models.decode import decode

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



def init_weights(model, path, name: str, keep: tuple[str, ...] = ()) -> None:
    """Load a checkpoint's weights into a freshly built `model` (fine-tuning); one-sentence errors.

    keep: parameter-name prefixes (`train.init_keep`) that keep the model's own initialisation: the
    checkpoint's weights under them are not copied, and they may differ from the checkpoint's in shape or
    depth (e.g. a Lite1 encoder under a Lite0 model's decoder). Every other weight must be in the checkpoint.
    """
    from safeland.models.checkpoint import load_weights, read_checkpoint

    ckpt = read_checkpoint(path)
    spec_name = (ckpt.get("spec") or {}).get("name")
    if spec_name != name:
        raise SafelandError(f"train.init_from {path}: holds a '{spec_name}' model but model.name is '{name}'; "
                            "fine-tune with the same architecture")
    if keep:
        own = model.state_dict()
        if not any(k.startswith(keep) for k in own):
            raise SafelandError(f"train.init_keep {list(keep)} matches no weight name of {name}")
        state = {k: v for k, v in ckpt["state_dict"].items() if not k.startswith(keep)}
        state.update({k: v for k, v in own.items() if k.startswith(keep)})
        ckpt = {**ckpt, "state_dict": state}
    load_weights(model, ckpt, f"train.init_from {path}: its weights do not fit model.kwargs (copy "
                              "them from that checkpoint's config" + (", or add the differing part to "
                              "train.init_keep)" if keep else ")"))


def _process_group():
    """(rank, world size, local rank, device) of this process; joins the process group under torchrun."""
    import torch
    import torch.distributed as dist

    rank, world, local_rank = _dist_info()
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend=backend)
    device = torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    return rank, world, local_rank, device


def name_prefixes(tc: dict, key: str) -> tuple[str, ...]:
    """`train.<key>` as a tuple of parameter-name prefixes (a list of strings in the config)."""
    value = tc.get(key) or []
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise SafelandError(f"train.{key} must be a list of parameter-name prefixes, e.g. [rgb_encoder.]; "
                            f"got {value!r}")
    return tuple(value)


def _freeze(model, prefixes: tuple[str, ...], name: str) -> None:
    """`train.freeze`: parameters whose names start with one of `prefixes` stop learning."""
    hit = 0
    for pname, p in model.named_parameters():
        if pname.startswith(prefixes):
            p.requires_grad_(False)
            hit += 1
    if hit == 0:
        raise SafelandError(f"train.freeze {list(prefixes)} matches no parameter name of {name}")


class Run:
    """One safety or detect training run: model, data, optimiser and the state checkpoints carry.

    Built in the order the RNGs must be drawn (seed, model, data), so a run is repeatable and a resumed one
    continues as the uninterrupted run would.
    """

    def __init__(self, cfg: dict, *, resume: bool, quiet: bool, stop_after_steps: int | None):
        import torch

        self.cfg, self.tc, self.quiet, self.stop_after_steps = cfg, cfg["train"], quiet, stop_after_steps
        tc = self.tc
        self.rank, self.world, local_rank, self.device = _process_group()
        if tc.get("threads"):
            torch.set_num_threads(cap_threads(int(tc["threads"]), "train.threads"))
        self.out_dir = Path(cfg["out_dir"])
        self.last_path, self.best_path = self.out_dir / "last.pt", self.out_dir / "best.pt"
        self.is_main = self.rank == 0
        self.seed = int(cfg["seed"])
        _seed_all(self.seed)
        self._build_model_and_data(resume)
        self._build_optimiser()
        self.bs = int(tc["batch_size"])
        n_batches = len(self.train_ds) // (self.bs * self.world)
        if n_batches == 0:
            raise SafelandError(f"train.batch_size {self.bs} x {self.world} processes exceeds the "
                                f"{len(self.train_ds)} training samples")
        self.n_batches = int(tc["steps_per_epoch"]) if tc.get("steps_per_epoch") else n_batches
        self.start_epoch, self.start_batch, self.step = 0, 0, 0
        self.saved_step = None  # the step whose weights last.pt holds (None: no last.pt of this run yet)
        self.best, self.history = None, []
        self.resumed_loss, self.epoch_loss = (0.0, 0), (0.0, 0)
        if resume:
            self._resume()
        self.net = self.model
        if self.world > 1:
            self.net = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[local_rank] if self.device.type == "cuda" else None)
        self.t_start = time.time()
        self.max_time_s = float(tc["max_time_min"]) * 60 if tc.get("max_time_min") else None

    def _build_model_and_data(self, resume: bool) -> None:
        from safeland.models import create_loss, create_model

        cfg, tc = self.cfg, self.tc
        self.model = create_model(cfg["model"]["name"], **(cfg["model"].get("kwargs") or {})).to(self.device)
        if tc.get("init_from") and not resume:  # on resume, last.pt already holds the fine-tuned weights
            init_weights(self.model, tc["init_from"], cfg["model"]["name"], name_prefixes(tc, "init_keep"))
        self.loss_fn = create_loss(self.model.output_kind, **(cfg["loss"].get("kwargs") or {}))
        self.with_dfi = self.model.input_mode != "rgb"
        self.detect = cfg["task"] == "detect"
        if self.detect != (self.model.output_kind == "detections"):
            raise SafelandError(f"task {cfg['task']!r} does not fit model {cfg['model']['name']!r}: use task: "
                                "detect with a detector (centernet) and task: safety with a safety model")
        if self.detect:
            from safeland.training import detect as detect_training

            self.train_ds = detect_training.build_train_set(cfg, data_root(cfg), len(self.model.classes))
            self.val_ds = detect_training.build_val_sets(cfg, data_root(cfg)) if cfg["data"]["val"] else None
        else:
            self.train_ds = build_dataset(cfg, cfg["data"]["train"], training=True, with_dfi=self.with_dfi)
            self.val_ds = build_dataset(cfg, cfg["data"]["val"], training=False, with_dfi=self.with_dfi) \
                if cfg["data"]["val"] else None

    def _build_optimiser(self) -> None:
        import torch

        tc = self.tc
        frozen = name_prefixes(tc, "freeze")
        if frozen:
            _freeze(self.model, frozen, self.cfg["model"]["name"])
        self.params = [p for p in self.model.parameters() if p.requires_grad]
        opt_cls = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}.get(str(tc["optimizer"]).lower())
        if opt_cls is None:
            raise SafelandError(f"train.optimizer {tc['optimizer']!r} is unknown; use adam or adamw")
        self.optimizer = opt_cls(self.params, lr=float(tc["lr"]), weight_decay=float(tc["weight_decay"]))
        self.monitor = tc["monitor"]
        lower_better = lower_is_better(self.monitor)
        pc = tc["plateau"]
        self.scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            self.optimizer, mode="min" if lower_better else "max", factor=float(pc["factor"]),
            patience=int(pc["patience"]), min_lr=float(pc["min_lr"]))

    def _resume(self) -> None:
        from safeland.models import read_checkpoint

        if not self.last_path.is_file():
            raise SafelandError(f"resume: {self.last_path} does not exist; start without `resume` to begin training")
        state = read_checkpoint(self.last_path)
        ts = (state.get("extra") or {}).get("train_state")
        if ts is None:
            raise SafelandError(f"{self.last_path}: holds no training state to resume from")
        self.model.load_state_dict(state["state_dict"])
        self.optimizer.load_state_dict(ts["optimizer"])
        self.scheduler.load_state_dict(ts["scheduler"])
        self.start_epoch, self.start_batch, self.step = ts["epoch"], ts["batch"], ts["step"]
        self.saved_step = self.step
        self.best, self.history = ts["best"], ts["history"]
        # the loss summed over the interrupted epoch's steps so far, so that its log line covers all of them
        self.resumed_loss = tuple(ts.get("epoch_loss") or (0.0, 0))
        rng = ts["rng"]
        _set_rng_state(rng[self.rank] if isinstance(rng, list) and self.rank < len(rng) else rng)

    def non_finite(self, what: str, step: int) -> SafelandError:
        """The error that stops a run whose loss or weights became NaN or infinite at `step`; no checkpoint is
        written after it, so last.pt (and best.pt) keep the last finite weights."""
        kept = (f"{self.last_path} keeps the weights of step {self.saved_step}" if self.saved_step is not None
                else "no checkpoint was written")
        return SafelandError(f"training stopped at step {step}: {what} became non-finite; {kept}; lower train.lr "
                             "(or set train.grad_clip) and start again")

    def check_weights(self) -> None:
        """Raise `non_finite` if a weight or buffer is NaN or infinite (under DDP every process holds the same
        weights, so all of them stop together)."""
        if not finite_weights(self.model):
            raise self.non_finite("the weights (NaN or infinite)", self.step)

    def save(self, path: Path, metrics: dict | None = None, **kwargs) -> None:
        from safeland.models import save_checkpoint

        self.check_weights()  # never a checkpoint of NaN weights
        if metrics is None:
            metrics = self.history[-1] if self.history else None
        save_checkpoint(path, self.model, config=self.cfg, metrics=metrics, **kwargs)

    def save_last(self, epoch: int, batch: int) -> None:
        """last.pt with everything a resume needs (every process's RNG states under DDP)."""
        import torch.distributed as dist

        self.check_weights()  # on every process, before they gather: all stop together
        rng = _rng_state()
        if self.world > 1:
            gathered = [None] * self.world
            dist.all_gather_object(gathered, rng)
            rng = gathered
        if not self.is_main:
            return
        ts = {"optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(), "epoch": epoch,
              "batch": batch, "step": self.step, "best": self.best, "history": self.history, "rng": rng,
              "world_size": self.world, "epoch_loss": list(self.epoch_loss)}
        self.save(self.last_path, extra={"train_state": ts})
        self.saved_step = self.step

    def _loader(self, epoch: int, first: int):
        import torch

        bs, world, tc = self.bs, self.world, self.tc
        order = epoch_order(len(self.train_ds), self.seed, epoch)
        if self.n_batches * bs * world > len(order):  # steps_per_epoch longer than one pass: repeat it
            order = np.tile(order, math.ceil(self.n_batches * bs * world / len(order)))
        mine = order[: self.n_batches * bs * world].reshape(self.n_batches, world, bs)[:, self.rank]
        sampler = [list(map(int, b)) for b in mine[first:]]
        return torch.utils.data.DataLoader(
            self.train_ds, batch_sampler=sampler, collate_fn=collate, num_workers=int(tc["num_workers"]),
            # An own generator: creating the iterator must not draw from the global RNG, or a resumed epoch
            # (one iterator more) would diverge from the uninterrupted run.
            generator=torch.Generator().manual_seed(self.seed + epoch),
            worker_init_fn=_worker_init(self.seed + 100003 * epoch + 17 * self.rank)
            if int(tc["num_workers"]) else None)

    def train_epoch(self, epoch: int, first: int) -> tuple[bool, dict]:
        """One epoch from batch `first`; returns (stopped early, the epoch's record)."""
        import torch
        import torch.distributed as dist
        from tqdm import tqdm

        tc = self.tc
        set_epoch(self.train_ds, epoch)
        loader = self._loader(epoch, first)
        self.net.train()
        bar = tqdm(loader, total=self.n_batches, initial=first, desc=f"epoch {epoch + 1}/{tc['epochs']}",
                   disable=self.quiet or not self.is_main, dynamic_ncols=True, unit="step")
        run_loss, n_loss = self.resumed_loss if first > 0 else (0.0, 0)
        stopped = False
        for bi, batch in enumerate(bar, start=first):
            batch = {k: (v.to(self.device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
            outputs = self.net(batch["image"], batch.get("dfi") if self.with_dfi else None)
            loss, logs = self.loss_fn(outputs, batch)
            finite = torch.isfinite(loss.detach()).to(torch.float32).reshape(1)
            if self.world > 1:  # one process's NaN stops them all (else the others wait in the next all-reduce)
                dist.all_reduce(finite, op=dist.ReduceOp.MIN)
            if not bool(finite.item()):
                value = loss.item()
                raise self.non_finite(f"the training loss ({value})" if not math.isfinite(value)
                                      else "another process's training loss", self.step + 1)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if tc.get("grad_clip"):
                torch.nn.utils.clip_grad_norm_(self.params, float(tc["grad_clip"]))
            self.optimizer.step()
            self.step += 1
            run_loss += float(loss.item())
            n_loss += 1
            self.epoch_loss = (run_loss, n_loss)
            bar.set_postfix(loss=f"{run_loss / n_loss:.4f}", lr=f"{self.optimizer.param_groups[0]['lr']:.1e}")
            timed_out = self.max_time_s is not None and time.time() - self.t_start > self.max_time_s
            killed = self.stop_after_steps is not None and self.step >= self.stop_after_steps
            if (tc.get("ckpt_every_steps") and self.step % int(tc["ckpt_every_steps"]) == 0) or killed:
                self.save_last(epoch, bi + 1)
            if killed:
                stopped = True
                break
            if self.world > 1 and self.max_time_s is not None:  # every process must agree to stop
                flag = torch.tensor([1.0 if timed_out else 0.0])
                dist.all_reduce(flag, op=dist.ReduceOp.MAX)
                timed_out = bool(flag.item())
            if timed_out:
                self.save_last(epoch, bi + 1)
                stopped = True
                break
        bar.close()
        self.check_weights()  # before validation and the end-of-epoch checkpoints
        record = {"epoch": epoch + 1, "step": self.step, "train_loss": run_loss / max(n_loss, 1),
                  "lr": self.optimizer.param_groups[0]["lr"], "time_s": round(time.time() - self.t_start, 1)}
        return stopped, record

    def validate(self, record: dict) -> None:
        """Validation figures into `record`, the plateau scheduler's step, and best.pt when they improve."""
        cfg = self.cfg
        if self.detect:  # every process scores the whole validation set (COCO AP does not split into sums)
            from safeland.training import detect as detect_training

            vm = detect_training.validate(self.net, self.val_ds, full_frame_px=int(cfg["data"].get(
                "full_frame_px", detect_training.DETECT_DEFAULTS["full_frame_px"])),
                max_images=cfg["val"]["max_images"])
            record["val"] = vm
        else:
            vm = validate(self.net, self.val_ds, device=self.device, max_images=cfg["val"]["max_images"],
                          rank=self.rank, world=self.world, levels=self.model.levels)
            record["val"] = {k: vm[k] for k in ("n_images", "miou", "acc", "dice", "mse", "amse")}
        value = _monitor_value(vm, self.monitor)
        self.scheduler.step(value)
        if _better(self.monitor, value, self.best):
            self.best = value
            if self.is_main:
                self.save(self.best_path, metrics=record)
                if self.tc.get("save_half_best"):
                    self.save(self.out_dir / "best_fp16.pt", metrics=record, half=True)

    def log_epoch(self, record: dict) -> None:
        """Rewrite log.jsonl from the history and print a line (main process). Rewritten whole (atomically),
        so a resumed run neither repeats nor half-writes a line."""
        from tqdm import tqdm

        from safeland.io import atomic_path

        if not self.is_main:
            return
        with atomic_path(self.out_dir / "log.jsonl") as tmp:
            tmp.write_text("".join(json.dumps(r) + "\n" for r in self.history), encoding="utf-8")
        if self.quiet:
            return
        v = record.get("val")
        summary = ""
        if v and self.detect:
            summary = f", val mAP@50 {v['map50']:.3f} (" + ", ".join(
                f"{k} {s['map50']:.3f}" for k, s in v["sets"].items()) + ")"
        elif v:
            summary = f", val mIoU {v['miou']:.3f} acc {v['acc']:.3f} VU-AMSE {v['amse']['very_unsafe']}"
        tqdm.write(f"epoch {record['epoch']}: train loss {record['train_loss']:.4f}" + summary)
