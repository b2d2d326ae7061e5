"""`safeland evaluate` and `safeland map` in-process on tiny temporary data, plus real-data checks."""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from safeland.cli import main
from safeland.training.evaluate import confusion_image, evaluate, format_table
from safeland.static.predictor import Predictor
from tiny import write_tiny_checkpoint



@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    return write_tiny_checkpoint(tmp_path_factory.mktemp("m") / "tiny.pt", resize_short_px=64)


@pytest.fixture(scope="module")
def folder_data(tmp_path_factory):
    """3 images of 70x90 px with sim-map masks: grass (very safe), a person (very unsafe), unknown id 255."""
    root = tmp_path_factory.mktemp("data")
    (root / "images").mkdir()
    (root / "masks").mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        mask = np.full((70, 90), 3, np.uint8)
        mask[10:30, 20:50] = 10
        img = rng.integers(0, 256, (70, 90, 3), dtype=np.uint8)
        Image.fromarray(img).save(root / "images" / f"s_{i}.png")
        Image.fromarray(mask).save(root / "masks" / f"s_{i}.png")
    return root


def test_evaluate_cli_json_keys_and_confusion_png(tiny_ckpt, folder_data, tmp_path):
    out = tmp_path / "res.json"
    rc = main(["evaluate", "--model", str(tiny_ckpt), "--dataset", "folder", "--root", str(folder_data),
               "--split", "all", "--label-map", "sim", "--json", str(out), "--no-progress"])
    assert rc == 0
    res = json.loads(out.read_text())
    for k in ("n_images", "miou", "acc", "dice", "mse"):
        assert k in res
    assert set(res["amse"]) == {"very_unsafe", "unsafe", "moderately_safe", "safe", "very_safe", "total"}
    assert res["n_images"] == 3
    assert res["n_pixels"] == 3 * 70 * 90
    # ground truth holds only ranks 0 (person) and 4 (grass)
    cm = np.array(res["confusion"])
    assert cm[[1, 2, 3]].sum() == 0 and cm[0].sum() == 3 * 20 * 30
    assert res["amse"]["unsafe"] is None
    assert (tmp_path / "res_confusion.png").is_file()



def test_per_class_breakdown_by_hand(tiny_ckpt, folder_data):
    """--per-class: each source class' pixel count, predicted-rank shares and AMSE, computed by hand."""
    from safeland.labels import get_label_map

    res = evaluate(tiny_ckpt, "folder", folder_data, split="all", label_map="sim", progress=False, per_class=True)
    lm = get_label_map("sim")
    pred = Predictor.load(tiny_ckpt)
    names = {c.id: c.name for c in lm.classes if c.id in (3, 10)}  # the fixture's grass and person
    assert set(res["per_class"]) == set(names.values())
    for cid, name in names.items():
        preds = []
        for i in range(3):
            rgb = np.asarray(Image.open(folder_data / "images" / f"s_{i}.png"))
            mask = np.asarray(Image.open(folder_data / "masks" / f"s_{i}.png"))
            preds.append(pred.predict(rgb).ranks[mask == cid])
        p = np.concatenate(preds).astype(float)
        c = res["per_class"][name]
        d = p - c["rank"]
        assert c["n_pixels"] == len(p)
        assert c["amse"] == pytest.approx(np.mean(np.where(d > 0, 3 * d ** 2, d ** 2)))
        assert c["pred_fraction"] == pytest.approx([np.mean(p == r) for r in range(5)])
    assert res["per_class"][names[10]]["rank"] == 0 and res["per_class"][names[3]]["rank"] == 4
    assert "class " in format_table(res)


def test_class_pixels_ids_and_colours():
    from safeland.labels import class_pixels, get_label_map

    lm = get_label_map("semantic_drone")
    grass = lm.by_name("grass")
    ids = np.array([[grass.id, 0], [grass.id, grass.id]], np.uint8)
    assert class_pixels(ids, grass).tolist() == [[True, False], [True, True]]
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[0, 1] = grass.color
    assert class_pixels(rgb, grass).tolist() == [[False, True], [False, False]]

def test_evaluate_matches_predictor_by_hand(tiny_ckpt, folder_data):
    """Pooled metrics equal those computed directly from the predictor's maps."""
    from safeland import metrics
    from safeland.labels import get_label_map, to_ranks

    res = evaluate(tiny_ckpt, "folder", folder_data, split="all", label_map="sim", progress=False)
    pred = Predictor.load(tiny_ckpt)
    acc = metrics.RankAccumulator()
    lm = get_label_map("sim")
    for i in range(3):
        rgb = np.asarray(Image.open(folder_data / "images" / f"s_{i}.png"))
        gt = to_ranks(np.asarray(Image.open(folder_data / "masks" / f"s_{i}.png")), lm)
        acc.update(pred.predict(rgb).ranks, gt)
    want = acc.compute()
    assert res["miou"] == pytest.approx(want["miou"])
    assert res["amse"]["total"] == pytest.approx(want["amse"]["total"])


def test_evaluate_at_another_ground_scale_by_hand(tiny_ckpt, folder_data, capsys):
    """--ground-scale 0.5: the predictor sees each photo halved at half its working short side; the map is
    resized back (ranks nearest) and scored against the photo's own ground truth."""
    import cv2

    from safeland import metrics
    from safeland.labels import get_label_map, to_ranks
    from safeland.landing.benchmark import rescale_photo

    res = evaluate(tiny_ckpt, "folder", folder_data, split="all", label_map="sim", progress=False, ground_scale=0.5)
    pred = Predictor.load(tiny_ckpt).for_ground_scale(0.5)
    assert pred.resize_short_px == 32
    acc = metrics.RankAccumulator()
    for i in range(3):
        rgb = np.asarray(Image.open(folder_data / "images" / f"s_{i}.png"))
        gt = to_ranks(np.asarray(Image.open(folder_data / "masks" / f"s_{i}.png")), get_label_map("sim"))
        small = pred.predict(rescale_photo(rgb, 0.5)).ranks
        acc.update(cv2.resize(small, (90, 70), interpolation=cv2.INTER_NEAREST), gt)
    want = acc.compute()
    assert res["ground_scale"] == 0.5 and res["miou"] == pytest.approx(want["miou"])
    assert res["amse"]["total"] == pytest.approx(want["amse"]["total"])
    assert "ground scale 0.5x" in format_table(res)
    assert main(["evaluate", "--model", str(tiny_ckpt), "--dataset", "folder", "--root", str(folder_data),
                 "--split", "all", "--label-map", "sim", "--ground-scale", "0.5", "--no-progress"]) == 0
    assert "ground scale 0.5x" in capsys.readouterr().out
    assert main(["evaluate", "--model", str(tiny_ckpt), "--dataset", "folder", "--root", str(folder_data),
                 "--ground-scale", "0"]) == 2


def test_score_model_gets_three_grade_score_metrics(tiny_ckpt, folder_data, tmp_path):
    """A Ch. 3 regression model is also scored on its score map against the 3-grade ground truth."""
    import torch

    from safeland.labels import get_label_map, to_scores
    from safeland.models import create_model, save_checkpoint

    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "reg.pt", create_model("slz-regression", encoder="plain", pretrained=False),
                           config={"data": {"resize_short_px": 64}})
    res = evaluate(ckpt, "folder", folder_data, split="all", label_map="sim", progress=False)
    pred, lm = Predictor.load(ckpt), get_label_map("sim")
    assert pred.output_kind == "score"
    err = []
    for i in range(3):
        rgb = np.asarray(Image.open(folder_data / "images" / f"s_{i}.png"))
        gt, valid = to_scores(np.asarray(Image.open(folder_data / "masks" / f"s_{i}.png")), lm, return_valid=True)
        err.append(pred.predict(rgb).score[valid].astype(np.float64) - gt[valid])
    err = np.concatenate(err)
    assert res["score_mae"] == pytest.approx(np.abs(err).mean(), rel=1e-5)
    assert res["score_mse"] == pytest.approx((err ** 2).mean(), rel=1e-5)
    assert "3-grade score" in format_table(res)
    # rank models report no score metrics (their score is on the 5-rank scale)
    assert "score_mae" not in evaluate(tiny_ckpt, "folder", folder_data, split="all", label_map="sim",
                                       progress=False)


def test_evaluate_errors(tiny_ckpt, folder_data, tmp_path, capsys):
    base = ["evaluate", "--dataset", "folder", "--root", str(folder_data), "--split", "all", "--label-map", "sim",
            "--no-progress"]
    assert main(base + ["--model", str(tiny_ckpt), "--haze", "0.25"]) == 2
    assert "--haze needs depth" in capsys.readouterr().err
    assert main(base + ["--model", str(tmp_path / "none.pt")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    assert main(["evaluate", "--model", str(tiny_ckpt), "--dataset", "folder", "--root", str(tmp_path / "x")]) == 2


def test_confusion_image_is_rgb():
    img = confusion_image(np.eye(5, dtype=int) * 10, "t")
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3


def test_map_cli_outputs_overwrite_and_bad_image(tiny_ckpt, tmp_path, capsys):
    a = tmp_path / "a.png"
    Image.fromarray(np.random.default_rng(1).integers(0, 256, (75, 130, 3), dtype=np.uint8)).save(a)
    out = tmp_path / "out"
    assert main(["map", str(a), "--out", str(out), "--model", str(tiny_ckpt), "--save", "all"]) == 0
    for suffix in ("_ranks.png", "_score.png", "_heat.jpg", "_overlay.jpg"):
        im = np.asarray(Image.open(out / f"a{suffix}"))
        assert im.shape[:2] == (75, 130)
    z = np.load(out / "a.npz")
    assert z["ranks"].shape == (75, 130) and z["ranks"].dtype == np.uint8
    assert z["score"].dtype == np.float16 and 0 <= z["confidence"].min() <= z["confidence"].max() <= 1
    # same maps as the library call (the default backend is auto: onnxruntime when installed)
    smap = Predictor.load(tiny_ckpt, backend="auto").predict(np.asarray(Image.open(a).convert("RGB")))
    np.testing.assert_array_equal(z["ranks"], smap.ranks)
    assert main(["map", str(a), "--out", str(out), "--model", str(tiny_ckpt), "--save", "all"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["map", str(a), "--out", str(out), "--model", str(tiny_ckpt), "--save", "all", "--overwrite"]) == 0
    bad = tmp_path / "broken.jpg"
    bad.write_bytes(b"\xff\xd8\xff not really a jpeg")
    # a bad image among good ones: refused before anything is written, not even the output folder
    assert main(["map", str(a), str(bad), "--out", str(tmp_path / "o2"), "--model", str(tiny_ckpt)]) == 2
    assert "broken.jpg" in capsys.readouterr().err and not (tmp_path / "o2").exists()
    assert main(["map", str(a), "--out", str(tmp_path / "o3"), "--model", str(tmp_path / "missing.pt")]) == 2
    assert not (tmp_path / "o3").exists()


def test_map_cli_with_sites(tiny_ckpt, tmp_path):
    a = tmp_path / "b.png"
    Image.fromarray(np.full((64, 96, 3), 90, np.uint8)).save(a)
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)).save(a)
    rc = main(["map", str(a), "--out", str(tmp_path / "o"), "--model", str(tiny_ckpt), "--sites",
               "--footprint-px", "8", "--mode", "threshold", "--min-rank", "0", "--min-confidence", "0"])
    assert rc == 0
    doc = json.loads((tmp_path / "o" / "b_sites.json").read_text())
    assert Image.open(tmp_path / "o" / "b_sites.jpg").size == (96, 64)  # the sites picture, in --pictures' format
    # Sites are chosen on the cautious merge of the 1x and 2x maps; the written map is the 1x pass.
    from safeland.static.merge import merge_cautious
    from safeland.landing import LandingSpec, select_sites

    pred = Predictor.load(tiny_ckpt, backend="auto")
    rgb = np.asarray(Image.open(a).convert("RGB"))
    cautious = merge_cautious(pred.predict_zooms(rgb, zooms=(1, 2)))
    expected = select_sites(cautious, LandingSpec(footprint_px=8, mode="threshold", min_rank=0, min_confidence=0))
    assert doc["zooms"] == [1.0, 2.0]
    assert doc["sites"][0]["center_px"] == list(expected.best.center_px)
    assert doc["sites"][0]["score"] == pytest.approx(expected.best.score, abs=1e-4)
    np.testing.assert_array_equal(np.load(tmp_path / "o" / "b.npz")["ranks"], pred.predict(rgb).ranks)
    # --zooms 1: the written map is the decision map; a bad list fails before anything is written.
    assert main(["map", str(a), "--out", str(tmp_path / "o1"), "--model", str(tiny_ckpt), "--sites",
                 "--footprint-px", "8", "--zooms", "1"]) == 0
    assert json.loads((tmp_path / "o1" / "b_sites.json").read_text())["zooms"] == [1.0]
    assert main(["map", str(a), "--out", str(tmp_path / "o2"), "--model", str(tiny_ckpt), "--sites",
                 "--footprint-px", "8", "--zooms", "0,2"]) == 2
    assert not (tmp_path / "o2").exists()
    # --max-disagreement: sites on the checked map of Predictor.predict_checked (mirror + half resolution)
    assert main(["map", str(a), "--out", str(tmp_path / "o4"), "--model", str(tiny_ckpt), "--sites",
                 "--footprint-px", "8", "--mode", "threshold", "--min-rank", "0", "--min-confidence", "0",
                 "--max-disagreement", "0.00002"]) == 0
    _, checked = pred.predict_checked(rgb, max_disagreement=0.00002)
    expected = select_sites(checked, LandingSpec(footprint_px=8, mode="threshold", min_rank=0, min_confidence=0))
    doc = json.loads((tmp_path / "o4" / "b_sites.json").read_text())
    assert (doc["sites"][0]["center_px"] if doc["sites"] else None) == \
        (list(expected.best.center_px) if expected.best else None)
    assert (checked.ranks == 255).any() and (checked.ranks != 255).any()  # the check refused some ground
    assert doc["disagreement_check"] == {"max_disagreement": 0.00002, "views": ["flip", 0.5]}
    import jsonschema

    schema = json.loads((Path(__file__).resolve().parents[1] / "safeland" / "schemas" / "sites-v1.json").read_text())
    jsonschema.validate(doc, schema)
    # --check-models: an independently initialised member joins the check (the map of predict_checked with it)
    member = write_tiny_checkpoint(tmp_path / "member.pt", resize_short_px=64, seed=1)
    from safeland.static.merge import disagreement

    second = Predictor.load(member)
    t = f"{float(np.median(disagreement([pred.predict(rgb), second.predict(rgb)]))):.6f}"  # refuses about half
    assert main(["map", str(a), "--out", str(tmp_path / "o5"), "--model", str(tiny_ckpt), "--sites",
                 "--footprint-px", "8", "--mode", "threshold", "--min-rank", "0", "--min-confidence", "0",
                 "--max-disagreement", t, "--check-views", "none", "--check-models", str(member)]) == 0
    _, checked = pred.predict_checked(rgb, views=(), max_disagreement=float(t), members=(second,))
    assert (checked.ranks == 255).any() and (checked.ranks != 255).any()
    expected = select_sites(checked, LandingSpec(footprint_px=8, mode="threshold", min_rank=0, min_confidence=0))
    doc = json.loads((tmp_path / "o5" / "b_sites.json").read_text())
    assert (doc["sites"][0]["center_px"] if doc["sites"] else None) == \
        (list(expected.best.center_px) if expected.best else None)
    assert doc["disagreement_check"] == {"max_disagreement": float(t), "views": [], "models": [str(member)]}
    jsonschema.validate(doc, schema)
    # every site option is checked before the first map is made, so a bad one writes nothing either
    for bad_options in (["--footprint-m", "-1"], ["--footprint-px", "8", "--check-views", "up"], ["--altitude-m", "40"], ["--footprint-px", "8", "--top-k", "0"],
                        ["--footprint-px", "8", "--mavlink", "udpout:127.0.0.1:14550"],
                        ["--footprint-px", "8", "--check-models", str(tiny_ckpt)],
                        ["--gsd-m", "0.05", "--altitude-m", "20", "--mavlink", "nonsense"]):
        assert main(["map", str(a), "--out", str(tmp_path / "o3"), "--model", str(tiny_ckpt), "--sites",
                     *bad_options]) == 2, bad_options
        assert not (tmp_path / "o3").exists(), bad_options


def test_default_model_on_real_aeroscapes(aeroscapes_root):
    """The shipped model, on two held-out AeroScapes test frames: finds the scene's layout better than chance."""
    from safeland.models.checkpoint import DEFAULT_WEIGHTS

    if not DEFAULT_WEIGHTS.is_file():
        pytest.skip("the shipped default model is not present in this checkout")
    res = evaluate("default", "aeroscapes", aeroscapes_root, split="test", label_map="aeroscapes-train",
                   max_images=2, progress=False)
    assert res["n_images"] == 2
    assert res["acc"] > 0.5
