"""Fuzzing the input readers with corrupted files (hypothesis): each either reads the file or raises one
SafelandError of one line that names it; never another exception, never a hang (hypothesis' deadline).

The corruptions start from a valid file of each kind (images, masks, depth, label maps, MOT, trajectories,
configs) and truncate it, overwrite bytes, insert bytes, or replace it with random bytes. CASES counts the
files tried (docs/reliability.md quotes the figures of a run).
"""

from __future__ import annotations

import io as pyio
import json
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from safeland.errors import SafelandError  # noqa: E402

CASES: Counter = Counter()
EXAMPLES = int(os.environ.get("SAFELAND_FUZZ_EXAMPLES", "60"))  # per file kind; docs/reliability.md used more
FUZZ = settings(max_examples=EXAMPLES, deadline=3000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _png(mode: str, arr: np.ndarray) -> bytes:
    buf = pyio.BytesIO()
    Image.fromarray(arr, mode=None).convert(mode).save(buf, format="PNG") if mode != "I;16" else \
        Image.fromarray(arr.astype(np.uint16)).save(buf, format="PNG")
    return buf.getvalue()


def _jpeg() -> bytes:
    buf = pyio.BytesIO()
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(buf, "JPEG")
    return buf.getvalue()


def _npy(arr) -> bytes:
    buf = pyio.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _npz(**arrays) -> bytes:
    buf = pyio.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


RGB = np.random.default_rng(1).integers(0, 255, (20, 24, 3), dtype=np.uint8)
VALID = {
    "photo.png": _png("RGB", RGB),
    "photo.jpg": _jpeg(),
    "mask.png": _png("L", (RGB[..., 0] % 12).astype(np.uint8)),
    "depth.npy": _npy(np.linspace(1, 30, 20 * 24, dtype=np.float32).reshape(20, 24)),
    "depth.npz": _npz(depth_m=np.full((20, 24), 7.5, np.float32)),
    "depth.png": _png("I;16", (np.arange(20 * 24).reshape(20, 24) * 10 + 100)),
    "map.json": json.dumps({"name": "m", "classes": [{"name": "grass", "id": 0, "rank": 4},
                                                     {"name": "road", "id": 1, "rank": 1}], "ignore": [255]}).encode(),
    "map.yaml": b"name: m\nextends: sim\nignore: [0]\n",
    "gt.txt": b"".join(f"{f},{i},{10 + f},{20 + i},5,9,1,1,1\n".encode() for f in range(1, 9) for i in (1, 2)),
    "eth.txt": b"".join(f"{10 * f}\t{i}\t{0.5 * f:.2f}\t{i:.2f}\n".encode() for f in range(8) for i in (1, 2)),
    "sdd.txt": b"".join(f'{i} {f} 10 {f + 20} 30 {12 * f} 0 0 0 "Pedestrian"\n'.encode()
                        for f in range(8) for i in (0, 1)),
    "train.yaml": b"model: {name: or-slznet}\ndata:\n  train: [{dataset: folder, root: x}]\n"
                  b"train: {epochs: 2, lr: 0.001}\n",
    "forecast.yaml": b"task: forecast\nout_dir: run\nobs: 8\npred: 12\nmodel: {hidden: 16}\ntrain: {epochs: 1}\n"
                     b"data:\n  eth_ucy: {root: x, scene: eth}\n",
}


def _read(kind: str, path: Path):
    """The reader for each file kind, as the commands call it."""
    from safeland import io
    from safeland.static import cues
    from safeland.dynamic.forecast import data as fdata
    from safeland.labels import get_label_map

    if kind in ("photo.png", "photo.jpg"):
        io.check_images([path], decode=True, min_px=io.MIN_IMAGE_PX)
        return io.read_image(path)
    if kind == "mask.png":
        return io.read_label_image(path)
    if kind.startswith("depth."):
        return cues.read_depth(path)
    if kind.startswith("map."):
        return get_label_map(path)
    if kind == "gt.txt":
        return fdata.read_mot_tracks(path, gsd_m=0.05)
    if kind == "eth.txt":
        return fdata.read_eth_ucy(path)
    if kind == "sdd.txt":
        return fdata.read_sdd(path, gsd_m=0.05)
    if kind == "train.yaml":
        from safeland.training.config import load_config

        return load_config(path)
    if kind == "forecast.yaml":
        from safeland.training.config import load_config

        return load_config(path, default_task="forecast")
    raise AssertionError(kind)


@st.composite
def corrupted(draw, valid: bytes) -> bytes:
    how = draw(st.sampled_from(["truncate", "overwrite", "insert", "random", "text"]))
    if how == "truncate":
        return valid[:draw(st.integers(0, max(len(valid) - 1, 0)))]
    if how == "random":
        return draw(st.binary(max_size=2048))
    if how == "text":  # a text file's characters swapped for others (digits, signs, separators, unicode)
        chars = st.sampled_from(list("0123456789-.,eE+ \t\n:{}[]\"'#nanif") + ["\u00e9", "\x00", "\ufeff"])
        data = bytearray(valid)
        for _ in range(draw(st.integers(1, 8))):
            pos = draw(st.integers(0, max(len(data) - 1, 0)))
            data[pos:pos + 1] = draw(chars).encode()
        return bytes(data)
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 6))):
        pos = draw(st.integers(0, max(len(data) - 1, 0)))
        chunk = draw(st.binary(min_size=1, max_size=16))
        if how == "overwrite":
            data[pos:pos + len(chunk)] = chunk
        else:
            data[pos:pos] = chunk
    return bytes(data)


@pytest.mark.parametrize("kind", sorted(VALID))
def test_valid_file_reads(kind, tmp_path):
    path = tmp_path / kind
    path.write_bytes(VALID[kind])
    _read(kind, path)


@pytest.mark.parametrize("kind", sorted(VALID))
def test_corrupted_file_reads_or_is_refused_in_one_line(kind, tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")

    @FUZZ
    @given(data=corrupted(VALID[kind]))
    def run(data):
        path = folder / kind
        path.write_bytes(data)
        CASES[kind] += 1
        try:
            _read(kind, path)
        except SafelandError as exc:
            msg = str(exc)
            assert "\n" not in msg, msg
            assert str(path) in msg, msg

    run()


@settings(max_examples=max(EXAMPLES // 2, 10), deadline=5000, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=corrupted(VALID["depth.npy"]))
def test_cues_command_writes_complete_outputs_or_none(data, tmp_path_factory, capsys):
    from safeland.cli import main

    folder = tmp_path_factory.mktemp("cues")
    depth = folder / "d.npy"
    depth.write_bytes(data)
    out = folder / "out"
    CASES["cues command"] += 1
    rc = main(["cues", str(depth), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    if rc == 0:
        names = sorted(p.name for p in out.iterdir())
        assert names == ["d_depth.png", "d_dfi.png", "d_flatness.png", "d_inclination.png"], names
        for p in out.iterdir():
            Image.open(p).load()
    else:
        assert rc == 2 and len(err.splitlines()) == 1 and str(depth) in err, err
        assert not out.exists() or not list(out.iterdir())


def test_report_cases(capsys):
    """Print the number of files tried per kind (run after the fuzz tests: `pytest -s` shows it)."""
    with capsys.disabled():
        print(f"\nfuzz cases: {dict(CASES)} total {sum(CASES.values())}")
