"""Outputs: permissions follow the umask, temporary files are recognisable and cleaned, sets appear whole."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from safeland import io
from safeland.cli import main


@pytest.fixture
def umask():
    before = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(before)


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_outputs_follow_the_umask(tmp_path, umask, mask, mode):
    umask(mask)
    for path in (io.write_png(tmp_path / "a.png", np.zeros((4, 4), np.uint8)),
                 io.write_json(tmp_path / "a.json", {"x": 1}),
                 io.write_npz(tmp_path / "a.npz", x=np.zeros(3))):
        assert stat.S_IMODE(path.stat().st_mode) == mode, path


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temporary_files_are_recognisable_and_a_dead_runs_are_removed(tmp_path):
    seen = []
    with io.atomic_path(tmp_path / "x.npz") as tmp:
        seen.append(tmp.name)
        tmp.write_bytes(b"partial")
    assert seen[0].startswith(f"{io.TEMP_PREFIX}{os.getpid()}-x.npz.") and not (tmp_path / seen[0]).exists()
    dead = tmp_path / f"{io.TEMP_PREFIX}{_dead_pid()}-img.npz.abc.npz"
    live = tmp_path / f"{io.TEMP_PREFIX}{os.getpid()}-img.png.abc.png"
    mine = tmp_path / "notes.txt"
    for f in (dead, live, mine):
        f.write_bytes(b"x")
    io.ensure_out_dir(tmp_path)
    assert not dead.exists() and live.exists() and mine.exists()


def test_a_failing_write_leaves_no_part_of_the_set(tmp_path, monkeypatch):
    dests = [tmp_path / "a_ranks.png", tmp_path / "a.npz"]
    with pytest.raises(RuntimeError):
        with io.atomic_paths(dests) as (png, npz):
            io.save_png(png, np.zeros((4, 4), np.uint8))
            raise RuntimeError("killed here")
    assert list(tmp_path.iterdir()) == []


def test_map_writes_each_image_set_whole(tmp_path, monkeypatch, capsys):
    imgs = []
    for name in ("a", "b"):
        p = tmp_path / f"{name}.png"
        Image.fromarray(np.random.default_rng(1).integers(0, 255, (40, 48, 3), dtype=np.uint8)).save(p)
        imgs.append(str(p))
    calls = {"n": 0}
    real = io.save_npz

    def fail_on_second(path, **arrays):
        calls["n"] += 1
        if calls["n"] == 2:  # b's last file: its four PNGs are already written to temporary files
            raise io.SafelandError("disk full (simulated)")
        real(path, **arrays)

    monkeypatch.setattr(io, "save_npz", fail_on_second)
    out = tmp_path / "out"
    assert main(["map", *imgs, "--out", str(out), "--save", "all"]) == 2
    names = sorted(p.name for p in out.iterdir())
    assert names == ["a.npz", "a_heat.jpg", "a_overlay.jpg", "a_ranks.png", "a_score.png"], names


def test_training_run_folder_loses_a_killed_runs_temporary_checkpoint(tmp_path):
    import yaml
    from test_train import make_folder_dataset, tiny_config
    from safeland.training.config import load_config
    from safeland.training.train import train

    out = tmp_path / "run"
    out.mkdir()
    stale = out / f"{io.TEMP_PREFIX}{_dead_pid()}-last.pt.xyz.pt"
    stale.write_bytes(b"")
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(tiny_config(make_folder_dataset(tmp_path / "d", n=2), out, epochs=1)))
    train(load_config(cfg), quiet=True)
    assert not stale.exists() and (out / "last.pt").is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(io.TEMP_PREFIX)]
