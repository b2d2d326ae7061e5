"""SIGKILL `safeland map` and `safeland train` at random moments; after each kill every file present is valid
(each image's map set complete or absent), and the next run (--overwrite / --resume) finishes with every output
valid and no temporary file left. KILLS records the figures (docs/reliability.md)."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from processes import signal_at
from safeland.io import TEMP_PREFIX

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork and POSIX signals")

# kills that landed (a draw after the run's end lets it finish), rounds, temporary files found after kills
KILLS = {"map": 0, "map_rounds": 0, "train": 0, "train_rounds": 0, "temp_files_cleaned": 0}
# kill rounds per command (SAFELAND_KILL_ROUNDS overrides both; docs/reliability.md quotes a longer run)
MAP_ROUNDS = int(os.environ.get("SAFELAND_KILL_ROUNDS", "6"))
TRAIN_ROUNDS = int(os.environ.get("SAFELAND_KILL_ROUNDS", "4"))
MAP_SET = ("_ranks.png", "_score.png", "_heat.jpg", "_overlay.jpg", ".npz")


def _run_to_end(args) -> None:
    from safeland.cli import main

    assert main([str(a) for a in args]) == 0


def _kill_at(args, delay_s: float) -> bool:
    """Run the command in a forked process (safeland and torch already imported: no start-up to wait for) and
    SIGKILL it after `delay_s`; returns whether it was killed (False: it had finished)."""
    killed, status = signal_at(args, signal.SIGKILL, delay_s)
    assert killed or status == 0, f"safeland {args[0]} failed before the kill"
    return killed


def _temp_files(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.startswith(TEMP_PREFIX)] if folder.is_dir() else []


def _check_maps(out: Path, stems, complete: bool) -> None:
    """Every output file decodes; each image's set is whole or absent (all present when `complete`)."""
    if not out.exists():
        assert not complete
        return
    for stem in stems:
        present = [(out / f"{stem}{s}").exists() for s in MAP_SET]
        assert all(present) or (not any(present) and not complete), (stem, present)
        if all(present):
            for s in MAP_SET[:-1]:
                Image.open(out / f"{stem}{s}").load()
            with np.load(out / f"{stem}.npz") as z:
                assert z["ranks"].shape == z["score"].shape


def test_map_survives_sigkill_at_random_moments(tmp_path):
    from tiny import write_tiny_checkpoint

    rng = np.random.default_rng(19)
    model = write_tiny_checkpoint(tmp_path / "tiny.pt", resize_short_px=64)
    imgs = []
    for i in range(16):
        p = tmp_path / f"img{i:02d}.png"
        Image.fromarray(rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)).save(p)
        imgs.append(p)
    stems = [p.stem for p in imgs]
    out = tmp_path / "maps"
    args = ["map", *imgs, "--out", out, "--model", model, "--threads", "1", "--save", "all"]
    t0 = time.time()
    assert not _kill_at(args, 600)  # an undisturbed run in a forked process, as the killed ones: its duration
    full_s = time.time() - t0
    for _ in range(MAP_ROUNDS):
        KILLS["map"] += _kill_at([*args, "--overwrite"], rng.uniform(0, full_s))
        KILLS["map_rounds"] += 1
        _check_maps(out, stems, complete=False)
        KILLS["temp_files_cleaned"] += len(_temp_files(out))
        _run_to_end([*args, "--overwrite"])
        _check_maps(out, stems, complete=True)
        assert _temp_files(out) == []


def test_train_survives_sigkill_at_random_moments(tmp_path):
    from test_train import make_folder_dataset, tiny_config

    rng = np.random.default_rng(91)
    cfg = tiny_config(make_folder_dataset(tmp_path / "data", n=8), tmp_path / "run", epochs=2)
    cfg["train"]["ckpt_every_steps"] = 1  # a checkpoint write at every step: many moments to be killed in
    cfg["val"] = {"max_images": 2}
    cfg_path = tmp_path / "cfg.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    run = tmp_path / "run"
    args = ["train", cfg_path, "--no-progress"]
    t0 = time.time()
    assert not _kill_at(args, 600)  # an undisturbed run in a forked process, as the killed ones: its duration
    full_s = time.time() - t0
    reference = [json.loads(line)["train_loss"] for line in (run / "log.jsonl").read_text().splitlines()]
    for _ in range(TRAIN_ROUNDS):
        KILLS["train"] += _kill_at([*args, "--overwrite"], rng.uniform(0, full_s))
        KILLS["train_rounds"] += 1
        KILLS["temp_files_cleaned"] += len(_temp_files(run))
        for name in ("last.pt", "best.pt"):  # whatever was there is a whole checkpoint
            if (run / name).exists():
                from safeland.models import read_checkpoint

                read_checkpoint(run / name)
        _run_to_end([*args, "--resume"] if (run / "last.pt").exists() else [*args, "--overwrite"])
        from safeland.models import load_model

        for name in ("last.pt", "best.pt"):
            load_model(run / name)
        log = [json.loads(line)["train_loss"] for line in (run / "log.jsonl").read_text().splitlines()]
        assert log == pytest.approx(reference, rel=1e-5)  # resumed: the same epochs, the same losses
        assert _temp_files(run) == []


def test_report_kills(capsys):
    with capsys.disabled():
        print(f"\nkills survived: {KILLS}")
