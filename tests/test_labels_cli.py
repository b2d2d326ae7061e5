"""`safeland labels` in-process on a tiny AeroScapes-layout dataset made in the test."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image

from safeland.cli import main


def _dataset(root):
    """Two sequences of an AeroScapes-style tree: left half road (id 10, rank S), right half person (id 1, VU)."""
    ids = np.full((12, 16), 10, np.uint8)
    ids[:, 8:] = 1
    for name in ("000001_001", "000001_002", "000002_001"):
        (root / "images").mkdir(parents=True, exist_ok=True)
        (root / "masks").mkdir(exist_ok=True)
        Image.fromarray(np.full((12, 16, 3), 90, np.uint8)).save(root / "images" / f"{name}.jpg")
        Image.fromarray(ids).save(root / "masks" / f"{name}.png")
    return ids


def test_labels_cli_ranks_scores_margin_and_overwrite(tmp_path, capsys):
    root, out = tmp_path / "aero", tmp_path / "out"
    _dataset(root)
    rc = main(["labels", "--dataset", "aeroscapes", "--root", str(root), "--out", str(out), "--scores",
               "--margin-px", "2"])
    assert rc == 0
    ranks = np.array(Image.open(out / "ranks" / "000001_001.png"))
    assert ranks.dtype == np.uint8 and ranks.shape == (12, 16)
    np.testing.assert_array_equal(ranks[0], [3] * 6 + [1] * 2 + [0] * 8)  # S, 2 px band of U, VU
    scores = np.array(Image.open(out / "scores" / "000001_001.png"))
    np.testing.assert_array_equal(scores[0], [255] * 6 + [0] * 10)  # safe road, unsafe band + person
    summary = json.loads((out / "labels.json").read_text())
    assert summary["frames"] == 3 and summary["label_map"] == "aeroscapes"
    assert summary["histogram"]["3"] == 3 * 12 * 6 and summary["histogram"]["0"] == 3 * 12 * 8
    # refuses to overwrite, then does with --overwrite
    rc = main(["labels", "--dataset", "aeroscapes", "--root", str(root), "--out", str(out)])
    assert rc == 2 and "already exist" in capsys.readouterr().err
    rc = main(["labels", "--dataset", "aeroscapes", "--root", str(root), "--out", str(out), "--overwrite",
               "--levels", "3"])
    assert rc == 0
    np.testing.assert_array_equal(np.array(Image.open(out / "ranks" / "000001_001.png"))[0], [2] * 8 + [0] * 8)


def test_labels_cli_user_map_split_and_errors(tmp_path, capsys):
    root = tmp_path / "aero"
    _dataset(root)
    user = tmp_path / "map.json"
    user.write_text(json.dumps({"name": "two", "classes": [{"name": "person", "id": 1, "rank": 0},
                                                           {"name": "road", "id": 10, "rank": 4}], "ignore": []}))
    out = tmp_path / "o1"
    rc = main(["labels", "--dataset", "auto", "--root", str(root), "--out", str(out), "--label-map", str(user),
               "--split", "all", "--no-ranks", "--scores"])
    assert rc == 0 and not (out / "ranks").exists() and len(list((out / "scores").glob("*.png"))) == 3
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "bad", "classes": [{"name": "road", "id": 10, "rank": 4}]}))
    rc = main(["labels", "--dataset", "aeroscapes", "--root", str(root), "--out", str(tmp_path / "o2"),
               "--label-map", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and "class id(s) 1 are not in label map 'bad'" in err and "000001_001.png" in err
    assert "Traceback" not in err
    rc = main(["labels", "--dataset", "midair", "--root", str(root), "--out", str(tmp_path / "o3")])
    assert rc == 2 and "not a recognised midair layout" in capsys.readouterr().err
    rc = main(["labels", "--dataset", "aeroscapes", "--root", str(root), "--out", str(tmp_path / "o4"),
               "--margin-m", "1"])
    assert rc == 2 and "ground sampling distance" in capsys.readouterr().err
