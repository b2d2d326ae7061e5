"""Dataset readers, splits, SafetyDataset (alignment under augmentation, haze, errors), shared real data."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from safeland.training.datasets import (
    AeroScapesReader,
    FolderReader,
    MidAirReader,
    SafetyDataset,
    SemanticDroneReader,
    UAVidReader,
    VALIDReader,
    apply_haze,
    concat_datasets,
    create_reader,
    detect_reader,
)
from safeland.training.datasets.splits import group_fold_split, hashed_group_split
from safeland.errors import SafelandError
from safeland.labels import parse_label_map

# ---- shared real data ------------------------------------------------------------------------------------


def _check_splits(reader, sizes):
    splits = {sp: reader.samples(sp) for sp in ("train", "val", "test")}
    assert {sp: len(v) for sp, v in splits.items()} == sizes
    ids = [s.id for v in splits.values() for s in v]
    assert len(ids) == len(set(ids)) == len(reader.samples("all"))
    groups = defaultdict(set)
    for sp, v in splits.items():
        for s in v:
            groups[reader.group_of(s)].add(sp)
    assert all(len(v) == 1 for v in groups.values()), "a sequence/flight appears in two splits"
    # deterministic: a new reader gives the same assignment
    again = type(reader)(reader.root)
    assert [s.id for s in again.samples("test")] == [s.id for s in splits["test"]]
    return splits


def test_aeroscapes_shared(aeroscapes_root):
    r = create_reader("aeroscapes", aeroscapes_root)
    assert r.layout == "shared" and len(r) == 181
    counts = defaultdict(int)
    for s in r.all_samples():
        counts[s.sequence] += 1
        assert s.image_path.is_file() and s.mask_path.is_file() and s.dataset == "aeroscapes"
    assert dict(counts) == {"041007": 10, "001101": 37, "040001": 71, "200002": 63}
    splits = _check_splits(r, {"train": 134, "val": 10, "test": 37})
    assert {s.sequence for s in splits["val"]} == {"041007"}
    assert {s.sequence for s in splits["test"]} == {"001101"}
    rnd = {sp: r.samples(sp, scheme="random", seed=0) for sp in ("train", "val", "test")}
    assert [len(v) for v in rnd.values()] == [145, 18, 18]
    assert [s.id for s in r.samples("test", scheme="random", seed=0)] == [s.id for s in rnd["test"]]
    assert [s.id for s in r.samples("test", scheme="random", seed=1)] != [s.id for s in rnd["test"]]
    with pytest.raises(SafelandError, match="no official split lists"):
        r.samples("train", scheme="official")


def test_semantic_drone_shared(semantic_drone_root):
    r = create_reader("icg", semantic_drone_root)
    assert isinstance(r, SemanticDroneReader) and r.layout == "shared" and len(r) == 240
    splits = _check_splits(r, {"train": 205, "val": 17, "test": 18})
    # contiguous blocks: val ids end in 80-89, test in 90-99 of each hundred
    assert all(80 <= int(s.frame) % 100 < 90 for s in splits["val"])
    assert all(90 <= int(s.frame) % 100 for s in splits["test"])


def test_midair_shared(midair_root):
    r = create_reader("midair", midair_root)
    assert r.layout == "shared" and len(r) == 30
    assert all(s.disparity_path is not None and s.disparity_path.is_file() for s in r.all_samples())
    assert len({s.sequence for s in r.all_samples()}) == 15
    splits = _check_splits(r, {"train": 20, "val": 4, "test": 6})
    # the same Kite trajectory in two climates (cloudy 3001, foggy 2001) stays in one split
    by_seq = {s.sequence: sp for sp, v in splits.items() for s in v}
    assert by_seq["cloudy_3001"] == by_seq["foggy_2001"]


def test_detect_shared_layouts(aeroscapes_root, semantic_drone_root, midair_root):
    assert isinstance(detect_reader(aeroscapes_root), AeroScapesReader)
    assert isinstance(detect_reader(semantic_drone_root), SemanticDroneReader)
    assert isinstance(detect_reader(midair_root), MidAirReader)
    with pytest.raises(SafelandError, match="not a recognised midair layout"):
        create_reader("midair", aeroscapes_root)


def test_real_items(aeroscapes_root, semantic_drone_root, midair_root):
    a = SafetyDataset(create_reader("aeroscapes", aeroscapes_root).samples("val")[:1], "aeroscapes-train",
                      resize_px=(360, 640))
    item = a[0]
    assert item["image"].shape == (3, 360, 640) and item["image"].dtype == torch.float32
    assert 0 <= item["image"].min() and item["image"].max() <= 1
    assert item["ranks"].dtype == torch.int64 and set(item["ranks"].unique().tolist()) <= {0, 1, 2, 3, 4, 255}
    s = SafetyDataset(create_reader("semantic_drone", semantic_drone_root).samples("test")[:1], "icg",
                      target="scores", margin_sigma_px=5, resize_px=256)
    it = s[0]
    assert it["scores"].shape == (256, 256) and it["valid"].all()
    m = SafetyDataset(create_reader("midair", midair_root).samples("train")[:2], "midair", with_dfi=True,
                      resize_px=128, haze_fraction=0.5)
    it = m[0]
    assert it["dfi"].shape == (3, 128, 128) and 0 <= it["dfi"].min() and it["dfi"].max() <= 1
    assert sum(bool(m[i]["hazed"]) for i in range(2)) == 1


# ---- official and generic layouts (synthetic trees) --------------------------------------------------


def _img(path: Path, h=8, w=10, value=100, mode="RGB"):
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.full((h, w, 3), value, np.uint8)
    Image.fromarray(arr).convert(mode).save(path)


def _mask(path: Path, h=8, w=10, value=1, rgb=None):
    path.parent.mkdir(parents=True, exist_ok=True)
    if rgb is not None:
        Image.fromarray(np.tile(np.array(rgb, np.uint8), (h, w, 1))).save(path)
    else:
        Image.fromarray(np.full((h, w), value, np.uint8)).save(path)


def test_aeroscapes_official_layout(tmp_path):
    for seq in ("000001", "000002", "000003"):
        for f in ("001", "002"):
            _img(tmp_path / "JPEGImages" / f"{seq}_{f}.jpg")
            _mask(tmp_path / "SegmentationClass" / f"{seq}_{f}.png", value=10)
    (tmp_path / "ImageSets").mkdir()
    (tmp_path / "ImageSets" / "trn.txt").write_text("000001_001\n000001_002\n000002_001\n000002_002\n")
    (tmp_path / "ImageSets" / "val.txt").write_text("000003_001\n000003_002\n")
    r = detect_reader(tmp_path)
    assert isinstance(r, AeroScapesReader) and r.layout == "official" and len(r) == 6
    assert [s.id for s in r.samples("val", scheme="official")] == ["000003_001", "000003_002"]
    assert len(r.samples("train", scheme="official")) == 4
    assert sum(len(r.samples(sp)) for sp in ("train", "val", "test")) == 6


def test_semantic_drone_kaggle_and_official_layouts(tmp_path):
    k = tmp_path / "kaggle" / "dataset" / "semantic_drone_dataset"
    for i in ("000", "001"):
        _img(k / "original_images" / f"{i}.jpg")
        _mask(k / "label_images_semantic" / f"{i}.png", value=3)
    r = create_reader("semantic_drone", tmp_path / "kaggle")
    assert r.layout == "kaggle" and len(r) == 2
    o = tmp_path / "official"
    _img(o / "training_set" / "images" / "040.jpg")
    _mask(o / "training_set" / "gt" / "semantic" / "label_images" / "040.png", rgb=(0, 102, 0))
    r = create_reader("semantic_drone", o)
    assert r.layout == "official" and r.all_samples()[0].frame == "040"


def test_midair_official_layout(tmp_path):
    env = tmp_path / "Kite_training" / "sunny"
    for traj in ("trajectory_0001", "trajectory_0002", "trajectory_0003"):
        for f in ("000000", "000004"):
            _img(env / "color_left" / traj / f"{f}.JPEG")
            _mask(env / "segmentation" / traj / f"{f}.PNG", value=4)
            d = env / "depth" / traj / f"{f}.PNG"
            d.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(np.full((8, 10), 20.0, np.float16).view(np.uint16)).save(d)
    r = detect_reader(tmp_path)
    assert isinstance(r, MidAirReader) and r.layout == "official" and len(r) == 6
    s = r.all_samples()[0]
    assert s.sequence == "sunny_0001" and s.depth_path is not None and s.hfov_deg == 90.0
    assert r.default_label_map is None  # official ids differ from the 9-class 'midair' map
    assert create_reader("midair", tmp_path, label_map="my.json").default_label_map == "my.json"
    from safeland.training.datasets import load_depth_m
    np.testing.assert_allclose(load_depth_m(s), 20.0)
    assert len({r.split_of(x) for x in r.all_samples()}) == 3


def test_uavid_layout_and_official_split(tmp_path):
    for split, seqs in (("uavid_train", ("seq1", "seq2")), ("uavid_val", ("seq16",))):
        for seq in seqs:
            _img(tmp_path / split / seq / "Images" / "000000.png")
            _mask(tmp_path / split / seq / "Labels" / "000000.png", rgb=(128, 64, 128))
    _img(tmp_path / "uavid_test" / "seq21" / "Images" / "000000.png")  # unlabelled: skipped
    r = detect_reader(tmp_path)
    assert isinstance(r, UAVidReader) and len(r) == 3
    assert [s.sequence for s in r.samples("val", scheme="official")] == ["uavid_val-seq16"]
    ds = SafetyDataset(r.samples("all"), "uavid")
    assert (ds[0]["ranks"] == 3).all()  # road -> S


def test_valid_and_folder_layouts(tmp_path):
    for env in ("Airport/20m", "Seaside/50m"):
        _img(tmp_path / "valid" / env / "img" / "0001.png")
        _mask(tmp_path / "valid" / env / "label" / "0001.png", value=1)
    r = create_reader("valid", tmp_path / "valid")
    assert isinstance(r, VALIDReader) and {s.sequence for s in r.all_samples()} == {"Airport-20m", "Seaside-50m"}
    f = tmp_path / "folder"
    for name in ("a_1", "a_2", "b_1"):
        _img(f / "images" / f"{name}.jpg")
        _mask(f / "masks" / f"{name}.png")
    _img(f / "images" / "orphan.jpg")  # no mask: skipped
    r = create_reader("folder", f, label_map="uavid")
    assert isinstance(r, FolderReader) and len(r) == 3 and r.default_label_map == "uavid"
    assert {s.sequence for s in r.all_samples()} == {"a", "b"}


def test_unrecognised_root(tmp_path):
    (tmp_path / "stuff").mkdir()
    with pytest.raises(SafelandError, match="no known dataset layout.*aeroscapes.*JPEGImages.*uavid"):
        detect_reader(tmp_path)
    with pytest.raises(SafelandError, match="not a recognised aeroscapes layout; expected shared"):
        create_reader("aeroscapes", tmp_path)
    with pytest.raises(SafelandError, match="no such folder"):
        create_reader("aeroscapes", tmp_path / "missing")
    with pytest.raises(SafelandError, match="unknown dataset 'x'.*aeroscapes"):
        create_reader("x", tmp_path)
    with pytest.raises(SafelandError, match="^split must be one of"):
        _folder(tmp_path).samples("training")


def test_hashed_group_split_fractions():
    class S:
        def __init__(self, seq, i):
            self.sequence, self.id = seq, f"{seq}_{i}"
    samples = [S(f"seq{g:02d}", i) for g in range(20) for i in range(5)]
    table = hashed_group_split(samples)
    n = {sp: sum(1 for s in samples if table[s.sequence] == sp) for sp in ("train", "val", "test")}
    assert n == {"train": 80, "val": 10, "test": 10}
    assert hashed_group_split(samples) == table
    assert set(hashed_group_split(samples[:10]).values()) == {"train"}  # 2 groups: too few to split


def test_group_folds_test_every_group_once(tmp_path):
    class S:
        def __init__(self, seq, i):
            self.sequence, self.id = seq, f"{seq}_{i}"
    samples = [S(f"seq{g:02d}", i) for g in range(12) for i in range(3)]
    tables = [group_fold_split(samples, f, 5) for f in range(5)]
    for f, t in enumerate(tables):  # each fold: test, val (the next fold) and train are disjoint groups
        assert set(t.values()) == {"train", "val", "test"}
        assert {g for g, sp in t.items() if sp == "val"} == {g for g, sp in tables[(f + 1) % 5].items() if sp == "test"}
    tested = [g for t in tables for g, sp in t.items() if sp == "test"]
    assert sorted(tested) == sorted({s.sequence for s in samples})  # every group tested exactly once
    with pytest.raises(SafelandError, match="only 12 groups"):
        group_fold_split(samples, 0, 13)
    r = _folder(tmp_path, n=6)  # a folder: every frame is its own group
    fold = {sp: {s.id for s in r.samples(sp, scheme="fold:1/3")} for sp in ("train", "val", "test")}
    assert sum(map(len, fold.values())) == 6 and not (fold["train"] & fold["test"]) and fold["val"]
    for bad in ("fold:3/3", "fold:0/2", "fold:x"):
        with pytest.raises(SafelandError, match="fold:F/N"):
            r.samples("test", scheme=bad)


# ---- SafetyDataset ------------------------------------------------------------------------------------

ONEHOT_MAP = parse_label_map({"name": "onehot", "classes": [
    {"name": "red", "id": 0, "rank": 0}, {"name": "green", "id": 1, "rank": 2},
    {"name": "blue", "id": 2, "rank": 4}], "ignore": []}, "onehot")


def _folder(tmp_path, n=3, h=24, w=32, depth=False, seed=0):
    """Images whose colour encodes the class: pixel of class k is pure red/green/blue (k = 0/1/2)."""
    rng = np.random.default_rng(seed)
    root = tmp_path / "ds"
    colors = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    for i in range(n):
        ids = np.kron(rng.integers(0, 3, (h // 4, w // 4)), np.ones((4, 4), int)).astype(np.uint8)
        (root / "images").mkdir(parents=True, exist_ok=True)
        (root / "masks").mkdir(exist_ok=True)
        Image.fromarray(colors[ids]).save(root / "images" / f"s{i}_{i:03d}.png")
        Image.fromarray(ids).save(root / "masks" / f"s{i}_{i:03d}.png")
        if depth:
            (root / "depth").mkdir(exist_ok=True)
            np.save(root / "depth" / f"s{i}_{i:03d}.npy", (1.0 + ids).astype(np.float32))
    return create_reader("folder", root, depth="depth" if depth else None)


def test_augmentation_keeps_image_and_labels_aligned(tmp_path):
    r = _folder(tmp_path)
    ds = SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=(16, 16), augment=True, seed=5)
    rank_of_channel = torch.tensor([0, 2, 4])
    seen_shapes = set()
    for epoch in range(4):
        ds.set_epoch(epoch)
        for i in range(len(ds)):
            item = ds[i]
            seen_shapes.add(tuple(item["image"].shape))
            np.testing.assert_array_equal(rank_of_channel[item["image"].argmax(0)], item["ranks"])
    assert seen_shapes == {(3, 16, 16)}
    # non-square output: only 180-degree rotations, shape kept
    ds2 = SafetyDataset(r.samples(), ONEHOT_MAP, augment=True, seed=1)
    for i in range(len(ds2)):
        item = ds2[i]
        assert item["image"].shape == (3, 24, 32)
        np.testing.assert_array_equal(rank_of_channel[item["image"].argmax(0)], item["ranks"])


def test_ground_scale_augmentation_rescales_pads_with_ignored_labels(tmp_path):
    r = _folder(tmp_path)
    colour_rank = torch.tensor([0, 2, 4])
    # a fixed quarter scale: the 24x32 image becomes 6x8 (one pixel per 4x4 class block), padded to the crop
    ds = SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=(16, 16), augment=True, seed=3, ground_scale=(0.25, 0.25))
    for i in range(len(ds)):
        item = ds[i]
        assert item["image"].shape == (3, 16, 16)
        known = item["ranks"] != 255
        assert int(known.sum()) == 6 * 8  # only the real pixels carry labels; the padding is ignored
        np.testing.assert_array_equal(colour_rank[item["image"].argmax(0)][known], item["ranks"][known])
    # twice as close: 48x64, every crop pixel labelled and (but for blended block edges) aligned
    ds = SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=(16, 16), augment=True, seed=3, ground_scale=(2.0, 2.0))
    item = ds[0]
    assert (item["ranks"] != 255).all()
    assert (colour_rank[item["image"].argmax(0)] == item["ranks"]).float().mean() > 0.9
    # a range: the scale changes from item to item and epoch to epoch, deterministically
    ds = SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=(16, 16), augment=True, seed=3, ground_scale=(0.25, 2.0))
    counts = set()
    for epoch in range(6):
        ds.set_epoch(epoch)
        counts |= {int((ds[i]["ranks"] != 255).sum()) for i in range(len(ds))}
    assert len(counts) > 2 and max(counts) == 256 and min(counts) < 256
    ds.set_epoch(2)
    torch.testing.assert_close(ds[1]["image"], ds[1]["image"])
    # validation items (no augmentation) are never rescaled
    val = SafetyDataset(r.samples(), ONEHOT_MAP, augment=False, ground_scale=(0.25, 2.0))
    assert val[0]["image"].shape == (3, 24, 32)
    for bad in ((2.0, 1.0), (0, 1), "x", (1, 2, 3)):
        with pytest.raises(SafelandError, match="ground_scale"):
            SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=16, augment=True, ground_scale=bad)
    with pytest.raises(SafelandError, match="crop_px"):
        SafetyDataset(r.samples(), ONEHOT_MAP, augment=True, ground_scale=(0.5, 2))


def test_ground_scale_config_key_is_checked():
    from safeland.training.config import load_config

    entry = "data.train=[{dataset: folder, root: x}]"
    cfg = load_config(None, [entry, "data.crop_px=64", "data.ground_scale=[0.25, 2.0]"])
    assert cfg["data"]["ground_scale"] == [0.25, 2.0]
    assert load_config(None, [entry])["data"]["ground_scale"] is None
    with pytest.raises(SafelandError, match="data.ground_scale"):
        load_config(None, [entry, "data.crop_px=64", "data.ground_scale=[2, 1]"])
    with pytest.raises(SafelandError, match="crop_px"):
        load_config(None, [entry, "data.ground_scale=[0.5, 2]"])


def test_geometry_moves_cues_with_labels(tmp_path):
    r = _folder(tmp_path)
    ds = SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=12, augment=True, seed=2)
    ids = np.kron(np.random.default_rng(3).integers(0, 3, (6, 8)), np.ones((4, 4), int)).astype(np.uint8)
    image = np.eye(3, dtype=np.uint8)[ids] * 255
    layers = {"ranks": ids.copy(), "dfi": np.eye(3, dtype=np.float32)[ids], "depth": ids.astype(np.float32)}
    for k in range(10):
        img, out = ds._geometry(image, dict(layers), np.random.default_rng(k))
        np.testing.assert_array_equal(img.argmax(2), out["ranks"])
        np.testing.assert_array_equal(out["dfi"].argmax(2), out["ranks"])
        np.testing.assert_array_equal(out["depth"], out["ranks"])


def test_dataset_is_deterministic(tmp_path):
    r = _folder(tmp_path)
    a = SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=16, augment=True, seed=9)
    b = SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=16, augment=True, seed=9)
    for i in range(len(a)):
        assert torch.equal(a[i]["image"], b[i]["image"]) and torch.equal(a[i]["ranks"], b[i]["ranks"])
    a.set_epoch(1)
    assert any(not torch.equal(a[i]["image"], b[i]["image"]) for i in range(len(a)))


def test_resize_labels_nearest_and_scores_target(tmp_path):
    r = _folder(tmp_path)
    ds = SafetyDataset(r.samples(), ONEHOT_MAP, resize_px=(12, 16), target="scores")
    item = ds[0]
    assert set(torch.unique(item["scores"]).tolist()) <= {0.0, 0.5, 1.0}  # nearest: no blended labels
    assert item["valid"].dtype == torch.bool and item["valid"].all()
    assert item["image"].shape == (3, 12, 16)


def test_haze_formula_by_hand():
    J = np.full((1, 3, 3), 0.2, np.float32)
    depth = np.array([[0.0, 5.0, 10.0]], np.float32)  # -> D = 0, 0.5, 1
    out = apply_haze(J, depth)
    T = np.exp(-2.0 * np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(out[0, :, 0], 0.2 * T + 1.0 * (1 - T), rtol=1e-6)
    assert out[0, 0, 0] == pytest.approx(0.2)  # nearest point: no haze
    sky = apply_haze(J, np.array([[1.0, 2.0, np.inf]], np.float32))
    assert sky[0, 2, 0] == pytest.approx(0.2 * np.exp(-2) + 1 - np.exp(-2))  # infinite depth: D = 1
    u8 = apply_haze((J * 255).astype(np.uint8), depth, beta=1.0, airlight=0.5)
    np.testing.assert_allclose(u8[0, 2, 0], (51 / 255) * np.exp(-1) + 0.5 * (1 - np.exp(-1)), rtol=1e-5)
    with pytest.raises(SafelandError, match="needs a depth map"):
        apply_haze(J, None)
    with pytest.raises(SafelandError, match="differs from image shape"):
        apply_haze(J, np.zeros((2, 2), np.float32))


def test_haze_subset_and_depth_requirements(tmp_path):
    r = _folder(tmp_path, n=8, depth=True)
    ds = SafetyDataset(r.samples(), ONEHOT_MAP, haze_fraction=0.25, seed=4)
    hazed = [i for i in range(len(ds)) if ds[i]["hazed"]]
    assert len(hazed) == 2 and hazed == sorted(ds.hazed)
    plain = SafetyDataset(r.samples(), ONEHOT_MAP)
    i = hazed[0]
    assert not torch.equal(ds[i]["image"], plain[i]["image"])
    assert torch.equal(ds[i]["ranks"], plain[i]["ranks"])  # haze changes the image only
    no_depth = _folder(tmp_path / "b", n=2)
    with pytest.raises(SafelandError, match="haze_fraction > 0 needs depth"):
        SafetyDataset(no_depth.samples(), ONEHOT_MAP, haze_fraction=0.5)
    with pytest.raises(SafelandError, match="with_dfi needs depth"):
        SafetyDataset(no_depth.samples(), ONEHOT_MAP, with_dfi=True)


def test_size_mismatch_is_a_clear_error(tmp_path):
    r = _folder(tmp_path, n=1)
    s = r.all_samples()[0]
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(s.mask_path)
    with pytest.raises(SafelandError, match=r"mask is 10x10 px but image .* is 32x24 px"):
        SafetyDataset([s], ONEHOT_MAP)[0]


@pytest.mark.parametrize("kind", ["gray", "rgba", "16bit"])
def test_odd_image_modes_load_as_rgb(tmp_path, kind):
    r = _folder(tmp_path, n=1)
    s = r.all_samples()[0]
    if kind == "gray":
        Image.fromarray(np.full((24, 32), 200, np.uint8)).save(s.image_path)
    elif kind == "rgba":
        Image.fromarray(np.full((24, 32, 4), 200, np.uint8)).save(s.image_path)
    else:
        Image.fromarray(np.full((24, 32), 4000, np.uint16)).save(s.image_path)
    item = SafetyDataset([s], ONEHOT_MAP)[0]
    assert item["image"].shape == (3, 24, 32)
    expected = 1.0 if kind == "16bit" else 200 / 255
    np.testing.assert_allclose(item["image"].numpy(), expected, atol=1e-6)


def test_unknown_label_in_dataset_names_the_file(tmp_path):
    r = _folder(tmp_path, n=1)
    s = r.all_samples()[0]
    Image.fromarray(np.full((24, 32), 7, np.uint8)).save(s.mask_path)
    with pytest.raises(SafelandError, match=rf"{s.mask_path.name}: class id\(s\) 7 are not in label map"):
        SafetyDataset([s], ONEHOT_MAP)[0]


def test_concat_datasets(tmp_path):
    a = SafetyDataset(_folder(tmp_path / "a", n=2).samples(), ONEHOT_MAP, crop_px=16)
    b = SafetyDataset(_folder(tmp_path / "b", n=3).samples(), ONEHOT_MAP, crop_px=16)
    mixed = concat_datasets([a, b])
    assert len(mixed) == 5
    batch = torch.utils.data.default_collate([mixed[i] for i in range(5)])
    assert batch["image"].shape == (5, 3, 16, 16) and batch["ranks"].shape == (5, 16, 16)
    c = SafetyDataset(_folder(tmp_path / "c", n=1).samples(), ONEHOT_MAP, target="scores")
    with pytest.raises(SafelandError, match="must share target"):
        concat_datasets([a, c])


def test_bad_arguments(tmp_path):
    r = _folder(tmp_path, n=1)
    with pytest.raises(SafelandError, match="crop_px must be"):
        SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=(0, 4))
    with pytest.raises(SafelandError, match="larger than the"):
        SafetyDataset(r.samples(), ONEHOT_MAP, crop_px=100)[0]
    with pytest.raises(SafelandError, match="target must be"):
        SafetyDataset(r.samples(), ONEHOT_MAP, target="logits")
    with pytest.raises(SafelandError, match="got no samples"):
        SafetyDataset([], ONEHOT_MAP)


def test_resizing_mask_before_conversion_equals_after(semantic_drone_root):
    import cv2

    from safeland.io import read_label_image
    from safeland.labels import to_ranks
    sample = create_reader("semantic_drone", semantic_drone_root).samples("val")[0]
    item = SafetyDataset([sample], "semantic_drone-train", resize_px=(200, 300))[0]
    ranks = to_ranks(read_label_image(sample.mask_path), "semantic_drone-train")
    expected = cv2.resize(ranks, (300, 200), interpolation=cv2.INTER_NEAREST)
    np.testing.assert_array_equal(item["ranks"].numpy(), expected)


def test_both_target_matches_ranks_and_scores_targets(tmp_path):
    """target="both" gives, from one read, exactly what the "ranks" and "scores" datasets give."""
    samples = _folder(tmp_path).samples()
    both = SafetyDataset(samples, ONEHOT_MAP, resize_px=(12, 16), target="both")[0]
    ranks = SafetyDataset(samples, ONEHOT_MAP, resize_px=(12, 16), target="ranks")[0]
    scores = SafetyDataset(samples, ONEHOT_MAP, resize_px=(12, 16), target="scores")[0]
    assert torch.equal(both["ranks"], ranks["ranks"]) and torch.equal(both["image"], ranks["image"])
    assert torch.equal(both["scores"], scores["scores"]) and torch.equal(both["valid"], scores["valid"])
    with pytest.raises(SafelandError, match="'ranks', 'scores' or 'both'"):
        SafetyDataset(samples, ONEHOT_MAP, target="grades")
