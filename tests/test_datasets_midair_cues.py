"""Mid-Air's camera looks forward: the inclination cue must use the level camera's zenith."""

import numpy as np

from safeland.static.cues import decode_midair_disparity, dfi
from safeland.training.datasets import SafetyDataset, create_reader
from safeland.io import read_label_image
from safeland.labels import to_ranks


def test_midair_samples_know_their_level_camera(midair_root):
    samples = create_reader("midair", midair_root).samples("all")
    assert samples and all(s.pitch_deg == 90.0 for s in samples)


def test_midair_ground_reads_horizontal_only_with_level_camera(midair_root):
    samples = create_reader("midair", midair_root).samples("all")
    checked = 0
    for s in samples[::5]:
        ranks = to_ranks(read_label_image(s.mask_path), "midair")
        ground = np.isin(ranks, (3, 4))  # road, dirt ground, ground vegetation
        if ground.mean() < 0.05:
            continue
        depth = decode_midair_disparity(s.disparity_path)
        nadir = dfi(depth, hfov_deg=s.hfov_deg)[..., 2]
        ds = SafetyDataset([s], "midair", with_dfi=True)
        level = ds[0]["dfi"][2].numpy()
        assert level.shape == ground.shape
        assert np.median(level[ground]) < 0.35 < np.median(nadir[ground])
        checked += 1
    assert checked >= 3
