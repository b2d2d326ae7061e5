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

from pathlib import Path

import yaml

from safeland.errors import SafelandError
from safeland.io import atomic_path, ensure_out_dir, refuse_earlier_run
from safeland.training.forecast import train as train_forecaster
from safeland.training.loop import Run


def train(cfg: dict, *, resume: bool = False, stop_after_steps: int | None = None, quiet: bool = False,
          overwrite: bool = False) -> dict:
    """Train a model as the config says; returns a summary (best metric, steps, paths).

    Dispatches on `cfg["task"]`: "safety" and "detect" run the loop below, "forecast" the forecaster's
    (`safeland.training.forecast.train`, whose summary has its own keys: out_dir, best, val_ade_m, ...).

    Args:
        cfg: a config from `load_config`.
        resume: continue from `<out_dir>/last.pt` (model, optimiser, scheduler, epoch/step, RNG states).
        stop_after_steps: stop (as if killed) right after this global step has been checkpointed; used by
            tests to simulate an interruption mid-epoch (safety and detect only).
        quiet: no progress bars.
        overwrite: start afresh in an `out_dir` that already holds a run (its checkpoints are replaced);
            without it (and without `resume`) such a folder is refused, so no trained model is lost unasked.
    """
    if cfg.get("task") == "forecast":
        if stop_after_steps is not None:
            raise SafelandError("stop_after_steps applies to the safety and detect tasks, not to task: forecast")
        return train_forecaster(cfg, resume=resume, progress=not quiet, overwrite=overwrite)
    import torch.distributed as dist


    out_dir = Path(cfg["out_dir"])
    refuse_earlier_run(out_dir, ("last.pt", "best.pt"), resume=resume, overwrite=overwrite)
    run = Run(cfg, resume=resume, quiet=quiet, stop_after_steps=stop_after_steps)
    if run.is_main:  # only now: a config that fails above (data, model, freeze, resume) leaves no run folder
        ensure_out_dir(out_dir)  # also removes the temporary checkpoints of a killed run
        with atomic_path(out_dir / "config.yaml") as tmp:
            tmp.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
    stopped = False
    for epoch in range(run.start_epoch, int(cfg["train"]["epochs"])):
        first = run.start_batch if epoch == run.start_epoch else 0
        stopped, record = run.train_epoch(epoch, first)
        if stopped and stop_after_steps is not None:
            break
        if run.val_ds is not None and ((epoch + 1) % int(cfg["val"]["every_epochs"]) == 0 or stopped
                                       or epoch + 1 == int(cfg["train"]["epochs"])):
            run.validate(record)
        run.history.append(record)
        run.log_epoch(record)
        if stopped:  # out of time mid-epoch: last.pt already points at the next batch of this epoch
            break
        run.save_last(epoch + 1, 0)
    if run.val_ds is None and run.is_main:  # nothing to select on: the last weights are the best we know
        run.save(run.best_path)
    if run.world > 1:
        dist.barrier()
    return {"best": run.best, "monitor": run.monitor, "steps": run.step, "epochs_done": len(run.history),
            "stopped": stopped, "last": str(run.last_path), "best_path": str(run.best_path),
            "world_size": run.world, "history": run.history}
