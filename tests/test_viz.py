import numpy as np
import pytest

from safeland import viz


def test_rank_palette_colours_and_ignore():
    ranks = np.array([[0, 1, 2], [3, 4, 255]], dtype=np.uint8)
    out = viz.rank_palette(ranks)
    assert out.shape == (2, 3, 3) and out.dtype == np.uint8
    assert tuple(out[0, 0]) == tuple(viz.RANK_COLORS[0])  # red
    assert tuple(out[1, 1]) == tuple(viz.RANK_COLORS[4])  # green
    assert tuple(out[1, 2]) == tuple(viz.IGNORE_COLOR)


def test_three_grade_palette_uses_extremes_and_middle():
    out = viz.rank_palette(np.array([[0, 1, 2]], dtype=np.uint8), levels=3)
    assert [tuple(c) for c in out[0]] == [tuple(viz.RANK_COLORS[k]) for k in (0, 2, 4)]


def test_heat_map_goes_red_to_green():
    out = viz.score_heat(np.array([[0.0, 0.5, 1.0]], dtype=np.float32))
    red, yellow, green = out[0].astype(int)
    assert red[0] > 200 and red[1] < 30
    assert yellow[0] > 200 and yellow[1] > 200 and yellow[2] < 30
    assert green[1] > 200 and green[0] < 30


def test_gray_maps_score_to_byte_and_nan_to_black():
    out = viz.score_gray(np.array([[0.0, 0.5, 1.0, np.nan]], dtype=np.float32))
    assert list(out[0, :, 0]) == [0, 128, 255, 0]


def test_overlay_and_panel_shapes():
    rgb = np.zeros((10, 20, 3), np.uint8)
    col = np.full((10, 20, 3), 200, np.uint8)
    assert viz.overlay(rgb, col, 0.5)[0, 0, 0] == 100
    p = viz.panel([rgb, np.zeros((5, 5), np.float32)], ["a", "b"], height_px=40)
    assert p.shape[0] == 40 + 24 and p.dtype == np.uint8


def test_bad_levels():
    with pytest.raises(ValueError):
        viz.rank_palette(np.zeros((2, 2), np.uint8), levels=4)
