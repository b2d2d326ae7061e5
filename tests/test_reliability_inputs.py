"""Reliability v2 (issue 32): detection, tracking and cluster inputs. Each case is one line, exit 2, nothing
written: malformed COCO ground truth for `detect-eval` (validated on load, boxes clipped to their image and
counted), non-finite MOT boxes for `track`, thread counts past the machine's CPUs, a bad photo under
`map --cluster`, `detect --out` into its own input folder, and a text file given as a checkpoint.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from safeland.cli import build_parser, main
from safeland.errors import SafelandError

PROJECT_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from tiny import write_tiny_checkpoint  # noqa: E402


def one_error_line(err: str, *needles: str) -> str:
    err = err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)
    return err


@pytest.fixture(scope="module")
def detector_ckpt(tmp_path_factory) -> Path:
    from safeland.models import create_model, save_checkpoint

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("det") / "d.pt"
    save_checkpoint(path, create_model("centernet", encoder="plain", pretrained=False, neck_channels=16,
                                       head_channels=16), config={"data": {"full_frame_px": 256}})
    return path


@pytest.fixture(scope="module")
def safety_ckpt(tmp_path_factory) -> Path:
    return write_tiny_checkpoint(tmp_path_factory.mktemp("safety") / "tiny.pt", resize_short_px=64)


# ------------------------------------------------------------------------------------ COCO ground truth
def valid_coco() -> dict:
    return {"images": [{"id": 1, "file_name": "a.png", "width": 60, "height": 40},
                       {"id": 2, "file_name": "b.png", "width": 60, "height": 40}],
            "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 2, 10, 10], "iscrowd": 0},
                            {"id": 2, "image_id": 2, "category_id": 2, "bbox": [5, 5, 20, 10]}],
            "categories": [{"id": 1, "name": "person"}, {"id": 2, "name": "car"}]}


def coco_folder(root: Path) -> Path:
    (root / "images").mkdir(parents=True, exist_ok=True)
    for name in ("a.png", "b.png"):
        Image.fromarray(np.full((40, 60, 3), 90, np.uint8)).save(root / "images" / name)
    return root


def _with(doc: dict, part: str, index: int, **changes) -> dict:
    doc = json.loads(json.dumps(doc))
    doc[part][index].update(changes)
    for k, v in changes.items():
        if v is DELETE:
            del doc[part][index][k]
    return doc


DELETE = object()
V = valid_coco()
MALFORMED = {  # name -> (document or raw text, words the message must hold)
    "annotation_not_an_object": ({**V, "annotations": [5, *V["annotations"]]}, ["annotations[0]", "object"]),
    "image_not_an_object": ({**V, "images": ["a.png", *V["images"]]}, ["images[0]", "object"]),
    "category_not_an_object": ({**V, "categories": [None]}, ["categories[0]"]),
    "categories_not_a_list": ({**V, "categories": 5}, ["categories"]),
    "null_bbox": (_with(V, "annotations", 0, bbox=None), ["annotations[0]", "bbox"]),
    "string_bbox": (_with(V, "annotations", 0, bbox="1,2,3,4"), ["annotations[0]", "bbox"]),
    "string_in_bbox": (_with(V, "annotations", 1, bbox=[1, "2", 3, 4]), ["annotations[1]", "bbox"]),
    "bool_in_bbox": (_with(V, "annotations", 1, bbox=[1, True, 3, 4]), ["annotations[1]", "bbox"]),
    "short_bbox": (_with(V, "annotations", 0, bbox=[1, 2, 3]), ["annotations[0]", "bbox"]),
    "nested_bbox": (_with(V, "annotations", 0, bbox=[[1, 2], [3, 4]]), ["annotations[0]", "bbox"]),
    "nan_bbox": (_with(V, "annotations", 0, bbox=[1, float("nan"), 3, 4]), ["annotations[0]", "finite"]),
    "inf_bbox": (_with(V, "annotations", 0, bbox=[1, 2, float("inf"), 4]), ["annotations[0]", "finite"]),
    "overflowing_bbox": (_with(V, "annotations", 0, bbox=[1e308, 2, 1e308, 4]), ["annotations[0]"]),
    "zero_area_box": (_with(V, "annotations", 0, bbox=[1, 2, 0, 4]), ["annotations[0]", "area"]),
    "box_outside_its_image": (_with(V, "annotations", 0, bbox=[100, 2, 5, 4]), ["annotations[0]", "outside"]),
    "missing_file_name": (_with(V, "images", 1, file_name=DELETE), ["images[1]", "file_name"]),
    "null_file_name": (_with(V, "images", 1, file_name=None), ["images[1]", "file_name"]),
    "missing_image_id": (_with(V, "images", 0, id=DELETE), ["images[0]", "id"]),
    "duplicate_image_id": (_with(V, "images", 1, id=1), ["images[1]", "id 1"]),
    "list_image_id": (_with(V, "images", 0, id=[1]), ["images[0]", "id"]),
    "null_category_id": (_with(V, "annotations", 0, category_id=None), ["annotations[0]", "category_id"]),
    "list_category_id": (_with(V, "annotations", 0, category_id=[1]), ["annotations[0]", "category_id"]),
    "unknown_image_id": (_with(V, "annotations", 1, image_id=9), ["annotations[1]", "image_id 9"]),
    "string_width": (_with(V, "images", 0, width="60"), ["images[0]", "width"]),
    "nan_height": (_with(V, "images", 0, height=float("nan")), ["images[0]", "height"]),
    "inf_width": (_with(V, "images", 0, width=float("inf")), ["images[0]", "width"]),
    "negative_width": (_with(V, "images", 0, width=-60), ["images[0]", "width"]),
    "string_iscrowd": (_with(V, "annotations", 0, iscrowd="no"), ["annotations[0]", "iscrowd"]),
    "null_category_name": ({**V, "categories": [{"id": 1, "name": None}]}, ["categories[0]", "name"]),
    "deep_nesting": ("[" * 100_000 + "]" * 100_000, ["nested"]),
    "deep_nesting_inside": ('{"images": ' + "[" * 100_000 + "]" * 100_000 + "}", ["nested"]),
    "huge_integer": ('{"images": [{"id": ' + "9" * 5000 + ', "file_name": "a.png"}]}', ["number"]),
    "not_an_object": ("[1, 2, 3]", ["COCO"]),
    "not_json": ("hello", ["not valid JSON"]),
    "not_utf8": (b"\xff\xfe{}", ["UTF-8"]),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_detect_eval_refuses_malformed_coco_in_one_line(case, tmp_path, monkeypatch, capsys, detector_ckpt):
    doc, needles = MALFORMED[case]
    coco_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    path = Path("gt.json")  # relative, as typed: the message must name it so
    if isinstance(doc, bytes):
        path.write_bytes(doc)
    else:
        path.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    assert main(["detect-eval", "--coco", "gt.json", "--images", "images", "--model", str(detector_ckpt),
                 "--json", "m.json", "--no-progress"]) == 2
    one_error_line(capsys.readouterr().err, "gt.json", *needles)
    assert not Path("m.json").exists()
    with pytest.raises(SafelandError):  # the library says the same
        from safeland.training.datasets.detection import read_coco

        read_coco(path, "images")


def test_a_coco_path_is_named_as_given(tmp_path, monkeypatch, capsys, detector_ckpt):
    """`coco/x.json` used to come out as `--coco/x.json` (cli.in_flags took the folder for the option)."""
    monkeypatch.chdir(tmp_path)
    Path("coco").mkdir()
    Path("coco/x.json").write_text("not json at all")
    Path("./coco/y.json").write_text(json.dumps({"images": [7]}))
    for given in ("coco/x.json", "./coco/y.json"):
        assert main(["detect-eval", "--coco", given, "--model", str(detector_ckpt)]) == 2
        err = one_error_line(capsys.readouterr().err, f"--coco {given}:")
        assert "--coco/" not in err


def test_relative_paths_are_not_taken_for_options(tmp_path, monkeypatch, capsys, detector_ckpt):
    """`dets/d.txt:1` and `images/b.png` open with a word that is also an option's name (`dets`, `images`):
    the messages said `--dets/d.txt:1` and `--images/b.png`."""
    monkeypatch.chdir(tmp_path)
    Path("dets").mkdir()
    Path("dets/d.txt").write_text("1,-1,nan,1,1,1,1\n")
    assert main(["track", "--dets", "dets/d.txt", "--out", "r.txt"]) == 2
    one_error_line(capsys.readouterr().err, "--dets dets/d.txt:1: NaN")
    coco_folder(Path("."))
    Path("images/b.png").write_bytes(b"not a png")
    Path("gt.json").write_text(json.dumps(valid_coco()))
    assert main(["detect-eval", "--coco", "gt.json", "--images", "images", "--model", str(detector_ckpt)]) == 2
    err = one_error_line(capsys.readouterr().err, "--coco gt.json: its image images/b.png: cannot be read")
    assert "--images/" not in err


def test_coco_boxes_past_their_image_are_clipped_and_counted(tmp_path, capsys, detector_ckpt):
    from safeland.training.datasets.detection import read_coco

    root = coco_folder(tmp_path / "data")
    doc = valid_coco()
    doc["annotations"] += [{"id": 3, "image_id": 1, "category_id": 1, "bbox": [-5, 30, 20, 20]},  # left, bottom
                           {"id": 4, "image_id": 2, "category_id": 2, "bbox": [50, 0, 30, 10]},  # right
                           {"id": 5, "image_id": 2, "category_id": 9, "bbox": [500, 0, 30, 10]}]  # a dropped class
    (root / "gt.json").write_text(json.dumps(doc))
    a, b = read_coco(root / "gt.json")
    np.testing.assert_allclose(a.boxes, [[1, 2, 11, 12], [0, 30, 15, 40]])
    np.testing.assert_allclose(b.boxes, [[5, 5, 25, 15], [50, 0, 60, 10]])
    assert (a.clipped, b.clipped) == (1, 1) and b.dropped == {"9": 1}
    # without sizes in the file, detect-eval reads them from the images and clips there
    for im in doc["images"]:
        del im["width"], im["height"]
    (root / "nosize.json").write_text(json.dumps(doc))
    for gt in ("gt.json", "nosize.json"):
        assert main(["detect-eval", "--coco", str(root / gt), "--model", str(detector_ckpt), "--no-progress"]) == 0
        captured = capsys.readouterr()
        assert "2 ground-truth box(es) reached past their image and were clipped to it" in captured.err
        assert "Traceback" not in captured.err


@pytest.mark.slow
def test_a_million_coco_boxes_are_validated_in_seconds(tmp_path, capsys):
    """The validation is vectorised: 10^6 boxes on 10^4 images (docs/reliability.md quotes the time printed)."""
    from safeland.training.datasets.detection import read_coco

    n_images, n_boxes = 10_000, 1_000_000
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 600, (n_boxes, 2)).round(2)
    wh = rng.uniform(1, 60, (n_boxes, 2)).round(2)
    boxes = np.concatenate([xy, wh], axis=1).tolist()
    img = rng.integers(1, n_images + 1, n_boxes).tolist()
    images = [{"id": i, "file_name": f"{i:06d}.jpg", "width": 640, "height": 640} for i in range(1, n_images + 1)]
    anns = [{"id": k + 1, "image_id": img[k], "category_id": 1 + k % 3, "bbox": boxes[k], "iscrowd": 0}
            for k in range(n_boxes)]
    path = tmp_path / "big.json"
    path.write_text(json.dumps({"images": images, "annotations": anns,
                                "categories": [{"id": 1, "name": "person"}, {"id": 2, "name": "car"},
                                               {"id": 3, "name": "tree"}]}))
    del anns, boxes
    from safeland.training.datasets import detection

    t0 = time.perf_counter()
    data = detection._load_json(path, str(path))
    t1, c1 = time.perf_counter(), time.process_time()
    with detection._gc_paused():  # as read_coco runs it
        samples = detection.coco_samples(data, str(path), tmp_path)
    t2, c2 = time.perf_counter(), time.process_time()
    kept = sum(len(s.boxes) for s in samples)
    clipped = sum(s.clipped for s in samples)
    expect_clipped = int(((xy + wh) > 640)[np.arange(n_boxes) % 3 != 2].any(axis=1).sum())
    assert len(samples) == n_images and kept == int((np.arange(n_boxes) % 3 != 2).sum())
    assert clipped == expect_clipped > 0
    total, cpu = time.perf_counter(), time.process_time()
    samples = read_coco(path, tmp_path)
    total, cpu = time.perf_counter() - total, time.process_time() - cpu
    with capsys.disabled():
        print(f"\n10^6 COCO boxes: json.load {t1 - t0:.2f} s, validation {t2 - t1:.2f} s wall / {c2 - c1:.2f} s "
              f"CPU; read_coco {total:.2f} s wall / {cpu:.2f} s CPU ({clipped} clipped)")
    assert t2 - t1 < 30


# ------------------------------------------------------------------------------------------ MOT boxes
@pytest.mark.parametrize("row", ["1,-1,1e308,10,1e308,5,0.9",  # left + width overflows to inf
                                 "1,-1,1e300,1e300,1e300,1e300,0.9",  # finite in float64, inf in float32
                                 "1,-1,-1e308,10,5,5,0.9",
                                 "1,-1,10,10,5,5,1e300",  # a score that is inf in float32
                                 "1,-1,10,10,5,5,0.9,nan"])
def test_track_refuses_non_finite_boxes_naming_file_and_line(row, tmp_path, capsys):
    det = tmp_path / "d.txt"
    det.write_text(f"1,-1,10,10,5,5,0.9\n{row}\n2,-1,11,10,5,5,0.9\n")
    assert main(["track", "--dets", str(det), "--out", str(tmp_path / "r.txt"), "--no-progress"]) == 2
    one_error_line(capsys.readouterr().err, f"{det}:2")
    assert not (tmp_path / "r.txt").exists()


# ------------------------------------------------------------------------------------------ --threads
def test_thread_counts_are_capped_at_the_cpus_with_a_warning(capsys):
    from safeland.cli.numbers import THREADS
    from safeland.machine import available_cpus

    cpus = available_cpus()
    assert cpus == (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count())
    assert THREADS("1") == 1 and capsys.readouterr().err == ""
    assert THREADS("100000") == cpus
    one_error_line(capsys.readouterr().err, "--threads 100000", f"{cpus} CPU", f"using {cpus}")
    import argparse

    for bad in ("0", "-3", "nan", "2.5", "many"):
        with pytest.raises(argparse.ArgumentTypeError):
            THREADS(bad)


# every command with a thread count; those whose module another engineer owns still use COUNT (see the report)
PENDING: set = set()  # (command, dest) of --threads options not capped yet


def _thread_options():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return [(name, a.dest, a.option_strings[0]) for name, p in sub.choices.items() for a in p._actions
            if a.dest in ("threads", "writers")]


@pytest.mark.parametrize("command,dest,flag", _thread_options())
def test_every_thread_option_is_capped(command, dest, flag, request):
    from safeland.machine import available_cpus

    if (command, dest) in PENDING:
        request.applymarker(pytest.mark.xfail(reason=f"safeland/cli: `{command} {flag}` still has type=COUNT",
                                              strict=False))
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    action = next(a for a in sub._actions if a.dest == dest)
    assert action.type("100000") == available_cpus()


def _run_cli(args, timeout):
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    try:
        return subprocess.run([sys.executable, "-m", "safeland", *args], capture_output=True, text=True,
                              timeout=timeout, env=env, cwd=PROJECT_ROOT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"safeland {args[0]} --threads 100000 hung (over {timeout} s)")


@pytest.mark.slow
def test_detect_and_map_run_with_an_absurd_thread_count(tmp_path, detector_ckpt, safety_ckpt):
    """`--threads 100000` ended `detect` with a segmentation fault (exit 139) and made `map` hang."""
    photo = tmp_path / "p.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 80, 3), dtype=np.uint8)).save(photo)
    for args in (["detect", str(photo), "--out", str(tmp_path / "d"), "--model", str(detector_ckpt)],
                 ["map", str(photo), "--out", str(tmp_path / "m"), "--model", str(safety_ckpt)]):
        res = _run_cli([*args, "--threads", "100000", "--no-progress"], timeout=120)
        assert res.returncode == 0, (res.returncode, res.stderr[-2000:])
        warning = [ln for ln in res.stderr.splitlines() if "--threads 100000" in ln]
        assert len(warning) == 1 and "using" in warning[0], res.stderr


# ------------------------------------------------------------------------------------ map --cluster
def _photos(folder: Path, n: int = 5, bad: int | None = 3) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        Image.fromarray(np.random.default_rng(i).integers(0, 256, (70, 100, 3), dtype=np.uint8)).save(
            folder / f"f{i}.jpg")
    if bad is not None:
        data = (folder / f"f{bad}.jpg").read_bytes()
        (folder / f"f{bad}.jpg").write_bytes(data[:len(data) // 2])  # a truncated body: the header reads
    return folder


@pytest.mark.slow
def test_map_on_a_cluster_names_a_bad_photo_and_leaves_no_outputs(tmp_path, capfd, safety_ckpt):
    pytest.importorskip("distributed")
    photos = _photos(tmp_path / "photos")
    out = tmp_path / "out"
    assert main(["map", str(photos), "--out", str(out), "--model", str(safety_ckpt), "--cluster", "local:2",
                 "--threads", "1", "--no-progress"]) == 2
    one_error_line(capfd.readouterr().err, "f3.jpg")
    assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())


@pytest.mark.slow
def test_map_on_dask_fails_whole_when_a_worker_cannot_read_a_photo(tmp_path, capfd, safety_ckpt):
    """A photo only a worker reads (a URI; here memory://, empty in the worker's process) fails on the worker:
    the outputs of the photos mapped before it are removed with the run's staging folder."""
    pytest.importorskip("distributed")
    from safeland.static.cluster import map_on_dask

    photos = _photos(tmp_path / "photos", n=4, bad=None)
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    sources = [str(photos / f"f{i}.jpg") for i in range(4)] + ["memory://nowhere/f9.jpg"]
    with pytest.raises(SafelandError, match="f9.jpg"):
        map_on_dask(sources, out, address="local:2", model=str(safety_ckpt), backend="torch", batch_size=1)
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
    assert "Traceback" not in capfd.readouterr().err
    written = map_on_dask(sources[:4], out, address="local:1", model=str(safety_ckpt), backend="torch")
    assert sorted(p.name for p in out.iterdir()) == sorted(["mine.txt"] + [Path(f).name for f in written])
    assert len(written) == 12


# ----------------------------------------------------------------------------- detect into its input
def test_detect_refuses_an_out_inside_its_input_folder(tmp_path, capsys, detector_ckpt):
    frames = _photos(tmp_path / "frames", n=2, bad=None)
    cases = [[str(frames), "--out", str(frames)],
             [str(frames), "--out", str(frames / "dets")],
             [str(frames / "f0.jpg"), str(frames / "f1.jpg"), "--out", str(frames)],
             [str(frames), "--out", str(tmp_path / "x" / ".." / "frames")]]
    for argv in cases:
        assert main(["detect", *argv, "--model", str(detector_ckpt), "--no-progress"]) == 2
        one_error_line(capsys.readouterr().err, "--out", "input")
    assert sorted(p.name for p in frames.iterdir()) == ["f0.jpg", "f1.jpg"]
    # a folder beside the photos, or below the folder of single photos, is fine
    assert main(["detect", str(frames / "f0.jpg"), "--out", str(tmp_path / "dets"), "--model", str(detector_ckpt),
                 "--no-progress"]) == 0
    assert (tmp_path / "dets" / "f0_dets.png").is_file()


# ----------------------------------------------------------------------------- text as a checkpoint
@pytest.mark.parametrize("content", [b"hello world\n", b"model: resnet\n", b'{"a": 1}\n', b"# comment\n", b"x\n",
                                     b"0.5 0.3\n", b"abc\n", b"", b"PK\x03\x04not really a zip"])
def test_a_text_file_is_not_called_a_checkpoint_that_could_run_code(content, tmp_path, capsys):
    from safeland.io import read_torch_file

    ck = tmp_path / "model.pt"
    ck.write_bytes(content)
    with pytest.raises(SafelandError) as err:
        read_torch_file(ck, "pass a .pt written by safeland train")
    msg = str(err.value)
    assert "could run code" not in msg and "not a PyTorch checkpoint" in msg and str(ck) in msg
    photo = tmp_path / "p.png"
    Image.fromarray(np.zeros((40, 40, 3), np.uint8)).save(photo)
    assert main(["map", str(photo), "--out", str(tmp_path / "o"), "--model", str(ck)]) == 2
    one_error_line(capsys.readouterr().err, str(ck), "not a PyTorch checkpoint")
    assert not (tmp_path / "o").exists()


def test_a_zip_that_is_not_a_checkpoint_and_a_real_checkpoint(tmp_path):
    import zipfile

    from safeland.io import read_torch_file

    z = tmp_path / "z.pt"
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("readme.txt", "hello")
    with pytest.raises(SafelandError, match="not a PyTorch checkpoint"):
        read_torch_file(z, "fix")
    good = tmp_path / "g.pt"
    torch.save({"a": torch.ones(2)}, good)
    assert read_torch_file(good, "fix")["a"].tolist() == [1.0, 1.0]
    legacy = tmp_path / "legacy.pt"
    torch.save({"a": 1}, legacy, _use_new_zipfile_serialization=False)
    assert read_torch_file(legacy, "fix") == {"a": 1}


def test_the_library_caps_thread_counts_too():
    """Issue 32: thread counts are capped in the library, not only in argparse (Predictor.load, Detector.load,
    the ONNX sessions and training all go through safeland.machine.cap_threads)."""
    from safeland.errors import SafelandError
    from safeland.machine import available_cpus, cap_threads

    with pytest.warns(UserWarning, match=f"threads 100000: this process may use {available_cpus()} CPU"):
        assert cap_threads(100000) == available_cpus()
    assert cap_threads(1) == 1
    for bad in (0, -3, 1.5, True, "2"):
        with pytest.raises(SafelandError, match="threads must be a whole number"):
            cap_threads(bad)
    import torch

    from safeland.static.predictor import Predictor

    before = torch.get_num_threads()
    try:
        with pytest.warns(UserWarning, match="this process may use"):
            Predictor.load("default", threads=100000)
        assert torch.get_num_threads() <= available_cpus()
    finally:
        torch.set_num_threads(before)
