"""The shared detection sets added for detector v2 (issue 33): tiny_people and car_lot, split by clip block and by
photo, never by frame or augmented copy."""

import pytest

from safeland.training.datasets.detection import SHARED_SETS, shared_detection_samples


@pytest.mark.parametrize("name", ["tiny_people", "car_lot"])
def test_new_sets_split_by_group_with_no_group_in_two_splits(shared_data, name):
    root = shared_data / "detection" / name
    if not root.is_dir():
        pytest.skip(f"{root} not found")
    assert name in SHARED_SETS
    splits = {sp: shared_detection_samples(name, root, sp) for sp in ("train", "val", "test")}
    groups = {sp: {s.group for s in samples} for sp, samples in splits.items()}
    assert all(splits.values()) and all(sum(len(s.boxes) for s in splits[sp]) > 0 for sp in splits)
    assert not (groups["train"] & groups["val"]) and not (groups["train"] & groups["test"]) \
        and not (groups["val"] & groups["test"])
    assert sum(len(v) for v in splits.values()) == len(shared_detection_samples(name, root, "all"))
    if name == "car_lot":  # the export made three augmented copies of each photo: they share a split
        assert max(sum(1 for s in shared_detection_samples(name, root, "all") if s.group == g)
                   for g in groups["train"]) >= 3


def test_training_crops_are_resampled_across_the_ground_band(tmp_path):
    """With the set's ground resolution and a band, a 1 m object (50 px at 2 cm/px) appears at 1 m / drawn
    resolution: between 10 px (0.1 m/px) and 100 px (0.01 m/px), and at many sizes in between."""
    import numpy as np
    from PIL import Image

    from safeland.errors import SafelandError
    from safeland.training.datasets.detection import DetectionSample
    from safeland.training.datasets.detection_dataset import DetectionTrainSet

    rgb = np.zeros((400, 400, 3), np.uint8)
    rgb[175:225, 175:225] = 255
    Image.fromarray(rgb).save(tmp_path / "a.png")
    s = DetectionSample(tmp_path / "a.png", np.array([[175, 175, 225, 225]], np.float32), np.array([0]))
    ds = DetectionTrainSet([s] * 40, 4, crop_px=256, gsd_m=0.02, ground_band_m=(0.01, 0.1), vflip=False)
    sizes = []
    for i in range(len(ds)):
        item = ds[i]
        k = item["mask"].argmax()
        if item["mask"][k] > 0:
            sizes.append(float(np.exp(item["size"][k].numpy()).max()) * 4)  # log size in output cells of 4 px
    assert sizes and 9 <= min(sizes) and max(sizes) <= 110 and max(sizes) / min(sizes) > 3
    with pytest.raises(SafelandError, match="ground_band_m"):
        DetectionTrainSet([s], 4, gsd_m=0.02, ground_band_m=(0.1, 0.01))
