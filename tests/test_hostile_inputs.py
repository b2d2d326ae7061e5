"""Hostile and careless input from issue 19: one line naming the file or option, exit 2, nothing written."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from safeland.cli import main


def png_claiming(path: Path, width: int, height: int) -> Path:
    """A PNG whose header claims width x height (the pixel data is a stub): what a decompression bomb looks like
    to a reader, without the gigabytes."""
    Image.new("L", (8, 8)).save(path)
    data = bytearray(path.read_bytes())
    ihdr = bytes(data[12:16]) + struct.pack(">II", width, height) + bytes(data[24:29])
    data[16:24] = struct.pack(">II", width, height)
    data[29:33] = struct.pack(">I", zlib.crc32(ihdr) & 0xFFFFFFFF)
    path.write_bytes(bytes(data))
    return path


def photo(path: Path, size=(48, 64)) -> Path:
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (*size, 3), dtype=np.uint8)).save(path)
    return path


def one_error_line(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)
    return err


@pytest.mark.parametrize("claimed", [(20000, 20000), (16001, 16000)])
def test_oversized_images_are_refused_with_the_tiling_advice(tmp_path, capsys, claimed):
    big = png_claiming(tmp_path / "big.png", *claimed)
    good = photo(tmp_path / "good.png")
    for argv in (["map", str(big), "--out", str(tmp_path / "out")], ["egomotion", str(big), str(good)]):
        assert main(argv) == 2
        one_error_line(capsys, str(big), "tiles", "256 megapixels")
    assert not (tmp_path / "out").exists()


def test_zero_byte_depth_and_image_files(tmp_path, capsys):
    for name in ("empty.npy", "empty.png", "empty.npz"):
        f = tmp_path / name
        f.write_bytes(b"")
        assert main(["cues", str(f), "--out", str(tmp_path / "c")]) == 2
        one_error_line(capsys, str(f))
    tiny = tmp_path / "tiny.npy"
    np.save(tiny, np.ones((1, 1)))
    assert main(["cues", str(tiny), "--out", str(tmp_path / "c")]) == 2
    one_error_line(capsys, str(tiny), "2x2")
    assert not (tmp_path / "c").exists()


def test_out_below_a_file_or_in_an_unwritable_place(tmp_path, capsys):
    a_file = tmp_path / "afile"
    a_file.write_text("mine")
    img = photo(tmp_path / "a.png")
    det = tmp_path / "det.txt"
    det.write_text("1,-1,10,10,5,5,0.9\n")
    cases = [["map", str(img), "--out", str(a_file / "sub")],
             ["export", "--onnx", str(a_file / "m.onnx")],
             ["track", "--dets", str(det), "--out", str(a_file / "r.txt")],
             ["track", "--dets", str(det), "--out", str(a_file / "r.txt"), "--overwrite"]]
    if Path("/proc").is_dir():
        cases.append(["map", str(img), "--out", "/proc/safeland-x"])
    for argv in cases:
        assert main(argv) == 2
        one_error_line(capsys, argv[argv.index("--out") + 1] if "--out" in argv else argv[-1])
    assert a_file.read_text() == "mine"


def test_negative_learning_rate_is_refused(tmp_path, capsys):
    from test_train import make_folder_dataset, tiny_config
    import yaml

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(tiny_config(make_folder_dataset(tmp_path / "d", n=2), tmp_path / "run")))
    for setting in ("train.lr=-1", "train.lr=.nan", "train.batch_size=2.5", "val.max_images=0", "seed=-3"):
        assert main(["train", str(cfg), "--set", setting, "--no-progress"]) == 2
        one_error_line(capsys, setting.split("=")[0])
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("argv,option", [
    (["track", "--dets", "d.txt", "--out", "r.txt", "--iou", "5"], "--iou"),
    (["track", "--dets", "d.txt", "--out", "r.txt", "--iou", "nan"], "--iou"),
    (["track", "--dets", "d.txt", "--out", "r.txt", "--iou", "-1"], "--iou"),
    (["track-eval", "--gt", "g.txt", "--res", "r.txt", "--iou", "0"], "--iou"),
    (["evaluate", "--dataset", "folder", "--root", "x", "--max-images", "-1"], "--max-images"),
    (["evaluate", "--dataset", "folder", "--root", "x", "--max-images", "0"], "--max-images"),
    (["labels", "--dataset", "folder", "--root", "x", "--out", "o", "--margin-px", "nan"], "--margin-px"),
    (["map", "a.png", "--out", "o", "--tile-px", "0"], "--tile-px"),
    (["map", "a.png", "--out", "o", "--tile-px", "100"], "--tile-px"),
    (["map", "a.png", "--out", "o", "--sites", "--min-confidence", "1.5"], "--min-confidence"),
    (["map", "a.png", "--out", "o", "--rank-threshold", "inf"], "--rank-threshold"),
    (["sim", "--out", "o", "--size", "-5"], "--size"),
    (["forecast-eval", "--dataset", "mot", "--root", "x", "--obs", "0"], "--obs"),
    (["dynamic", "--tracks", "t", "--images", "i", "--out", "o", "--z", "-2"], "--z"),
    (["cues", "x.npy", "--out", "o", "--fov-deg", "400"], "--fov-deg"),
])
def test_numeric_options_are_range_checked(argv, option, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    one_error_line(capsys, option)
    assert list(tmp_path.iterdir()) == []


def test_every_input_is_decoded_before_anything_is_written(tmp_path, capsys):
    good = photo(tmp_path / "good.png")
    one_px = tmp_path / "one_pixel.png"
    Image.new("RGB", (1, 1)).save(one_px)
    jpg = tmp_path / "cut.jpg"
    Image.open(good).save(jpg, quality=95)
    jpg.write_bytes(jpg.read_bytes()[: len(jpg.read_bytes()) // 2])  # a truncated body behind a valid header
    out = tmp_path / "out"
    assert main(["map", str(good), str(one_px), "--out", str(out)]) == 2
    one_error_line(capsys, str(one_px), "too small")
    # a missing model would be reported first if the images were checked only after it loads
    assert main(["map", str(good), str(jpg), "--out", str(out), "--model", str(tmp_path / "no.pt")]) == 2
    one_error_line(capsys, str(jpg), "truncated")
    assert main(["map", str(one_px), "--out", str(out)]) == 2  # the only input bad: no empty folder either
    assert not out.exists()


def test_label_map_messages_are_one_line(tmp_path, capsys):
    from test_train import make_folder_dataset

    data = make_folder_dataset(tmp_path / "d", n=1)
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nclasses:\n  - [a\n  b: {\n")
    ext = tmp_path / "ext.yaml"
    ext.write_text("name: y\nextends: nosuchmap\nclasses: {}\n")
    loop = tmp_path / "loop.yaml"
    loop.write_text(f"name: z\nextends: {loop}\n")
    for m, needle in ((bad, "line 4"), (ext, "nosuchmap"), (loop, "loop")):
        assert main(["labels", "--dataset", "folder", "--root", str(data), "--out", str(tmp_path / "o"),
                     "--label-map", str(m)]) == 2
        one_error_line(capsys, str(m), needle)
    assert not (tmp_path / "o").exists()


def test_trajectory_readers_refuse_bad_frame_ids_and_duplicates(tmp_path):
    from safeland.errors import SafelandError
    from safeland.dynamic.forecast.data import read_eth_ucy, read_sdd

    good = "".join(f"{10 * f}\t1\t{0.4 * f:.2f}\t1.0\n" for f in range(4))
    for bad, needle in (("-10\t1\t0.0\t0.0\n", "whole number"), ("10.5\t1\t0.0\t0.0\n", "whole number"),
                        ("10\t1\t9.0\t9.0\n", "appears again")):
        f = tmp_path / "eth.txt"
        f.write_text(good + bad)
        with pytest.raises(SafelandError, match=needle) as exc:
            read_eth_ucy(f)
        assert f"{f}:5" in str(exc.value)
    sdd = tmp_path / "annotations.txt"
    sdd.write_text('0 1 1 5 5 0 0 0 0 "Pedestrian"\n0 1 1 5 5 -12 0 0 0 "Pedestrian"\n')
    with pytest.raises(SafelandError, match=f"{sdd}:2: frame number must be a whole number"):
        read_sdd(sdd)


def test_an_image_under_the_stated_limit_is_not_refused_as_over_it(tmp_path, capsys):
    """Issue 32: a 196-megapixel image (under the 256 MP limit, over Pillow's own 179 MP) was refused as 'over 179
    megapixels ... larger than the 256 megapixels' limit. Within the limit it is decoded; this stub then fails as
    the truncated file it is."""
    from safeland.errors import SafelandError
    from safeland.io import open_image

    stub = png_claiming(tmp_path / "wide.png", 14000, 14000)
    with pytest.raises(SafelandError) as err:
        open_image(stub)
    assert "megapixels" not in str(err.value) and "cannot be read" in str(err.value)
