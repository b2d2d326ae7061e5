"""Tests of safeland.dynamic.egomotion: homography recovery, reliability flags, EgoMotion, warping helpers, CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from safeland.dynamic import egomotion as em
from safeland.dynamic.egomotion import geometry
from safeland.cli import main
from safeland.errors import SafelandError
from safeland.io import read_image, read_label_image, write_png


def texture(shape=(480, 640), seed=0) -> np.ndarray:
    """Multi-scale smooth random texture, uint8 RGB: textured everywhere, no repeats."""
    rng = np.random.default_rng(seed)
    h, w = shape
    acc = np.zeros((h, w), np.float32)
    for sigma, amp in ((1.5, 1.0), (4.0, 2.0), (12.0, 3.0)):
        n = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), sigma)
        acc += amp * n / n.std()
    g = np.clip(128 + 18 * acc, 0, 255).astype(np.uint8)
    return np.dstack([g, np.roll(g, 7, axis=1), np.roll(g, 5, axis=0)])


def warp(img, H):
    return cv2.warpPerspective(img, H, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR)


@pytest.fixture(scope="module")
def tex():
    return texture()


# ------------------------------------------------------------------ recovery on known warps

@pytest.mark.parametrize("method,tol_px", [("ncc", 0.5), ("hybrid", 0.5), ("orb", 3.0), ("sift", 1.0)])
def test_recovers_known_warp_of_synthetic_texture(tex, method, tol_px):
    rng = np.random.default_rng(1)
    for _ in range(2):
        Ht = em.random_homography(tex.shape, rng)
        H, info = em.estimate_homography(tex, warp(tex, Ht), method=method)
        assert info.reliable, info
        assert info.n_inliers >= 12 and 0 < info.inlier_ratio <= 1 and info.residual_px < 2.0
        assert 0.4 < info.coverage <= 1.0  # inliers spread over the frame
        assert em.corner_error_px(H, Ht, tex.shape) < tol_px
        assert H.shape == (3, 3) and H.dtype == np.float64 and H[2, 2] == pytest.approx(1.0)


def test_gray_and_rgb_inputs_agree(tex):
    Ht = em.random_homography(tex.shape, np.random.default_rng(2))
    b = warp(tex, Ht)
    H_rgb, _ = em.estimate_homography(tex, b, method="ncc")
    H_gray, _ = em.estimate_homography(cv2.cvtColor(tex, cv2.COLOR_RGB2GRAY), cv2.cvtColor(b, cv2.COLOR_RGB2GRAY))
    assert em.corner_error_px(H_rgb, H_gray, tex.shape) < 1e-6


def test_prior_guides_the_search_beyond_the_coarse_range(tex):
    # 25 % of the width: beyond the no-prior coarse search (max_motion_frac 0.2 of the coarsest level),
    # so plain NCC fails, and succeeds when the prior says roughly where to look.
    Ht = np.array([[1, 0, 165.0], [0, 1, 12.0], [0, 0, 1]])
    b = warp(tex, Ht)
    _, info0 = em.estimate_homography(tex, b, method="ncc")
    prior = np.array([[1, 0, 160.0], [0, 1, 10.0], [0, 0, 1]])
    H, info = em.estimate_homography(tex, b, method="ncc", prior=prior)
    assert not info0.reliable
    assert info.reliable and info.used_prior
    assert em.corner_error_px(H, Ht, tex.shape) < 0.5
    # hybrid: ORB supplies the guess where NCC alone fails
    Hh, infoh = em.estimate_homography(tex, b, method="hybrid")
    assert infoh.reliable and em.corner_error_px(Hh, Ht, tex.shape) < 0.5


def test_masked_movers_recovered_unmasked_follow_the_dominant_mover(tex):
    """A large rigid mover (a crop of another texture over 60 % of the frame) moves on its own.

    Unmasked, most correspondences sit on it and the estimate follows it; masked, H is the camera's.
    """
    h, w = tex.shape[:2]
    other = texture(seed=7)
    Ht = np.array([[1, 0, 6.0], [0, 1, -4.0], [0, 0, 1]]) @ em.random_homography(tex.shape, np.random.default_rng(3),
                                                                               0.02, 3.0, (0.98, 1.02), 0.01)
    a, b = tex.copy(), warp(tex, Ht)
    y0, y1, x0, x1 = 40, 440, 20, 430  # mover box in A; in B it moved by (+30, +18) px
    a[y0:y1, x0:x1] = other[y0:y1, x0:x1]
    b[y0 + 18:y1 + 18, x0 + 30:x1 + 30] = other[y0:y1, x0:x1]
    box_a = np.array([[x0, y0, x1 - 1, y1 - 1]])
    box_b = box_a + [30, 18, 30, 18]
    ma = em.boxes_to_mask(box_a, (h, w), pad_px=3)
    mb = em.boxes_to_mask(box_b, (h, w), pad_px=3)
    for method in ("ncc", "hybrid", "orb"):
        H_un, _ = em.estimate_homography(a, b, method=method)
        H_m, info_m = em.estimate_homography(a, b, mask=ma, mask_b=mb, method=method)
        assert info_m.reliable, (method, info_m)
        assert em.corner_error_px(H_m, Ht, tex.shape) < (3.0 if method == "orb" else 0.6), method
        assert em.corner_error_px(H_un, Ht, tex.shape) > 10.0, method  # the mask is what made it work
        assert info_m.coverage < 0.6  # only the unmasked part constrains H


def test_recovers_known_warps_of_real_frames(aeroscapes_root, semantic_drone_root):
    rng = np.random.default_rng(5)
    paths = (aeroscapes_root / "images" / "040001_030.jpg", sorted((semantic_drone_root / "images").glob("*.jpg"))[20])
    for path in paths:
        img = read_image(path)
        Ht = em.random_homography(img.shape, rng)
        b = np.clip(warp(img, Ht).astype(np.float32) * 1.03 + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
        for method in ("ncc", "hybrid"):
            H, info = em.estimate_homography(img, b, method=method)
            assert info.reliable, (path.name, method, info)
            assert em.corner_error_px(H, Ht, img.shape) < 1.0, (path.name, method)


def test_real_consecutive_frames_align_better_than_identity(aeroscapes_root):
    # 200002_003 -> _004: the camera moves ~20 px; people and cars (ids 1-3) move on their own.
    a = read_image(aeroscapes_root / "images" / "200002_003.jpg")
    b = read_image(aeroscapes_root / "images" / "200002_004.jpg")
    movers = [np.isin(read_label_image(aeroscapes_root / "masks" / f"200002_00{i}.png"), (1, 2, 3)) for i in (3, 4)]
    H, info = em.estimate_homography(a, b, mask=movers[0], mask_b=movers[1], method="hybrid")
    assert info.reliable, info
    ga, gb = (cv2.cvtColor(x, cv2.COLOR_RGB2GRAY).astype(np.float32) for x in (a, b))
    wa = em.warp_map(ga, H, gb.shape, nodata=np.nan)
    valid = np.isfinite(wa) & ~movers[1]
    err_h = np.abs(wa - gb)[valid].mean()
    err_id = np.abs(ga - gb)[~movers[0] & ~movers[1]].mean()
    assert err_h < 0.5 * err_id  # measured 4.5 vs 19.4 gray levels


# ------------------------------------------------------------------ reliability flags

@pytest.mark.parametrize("method", em.METHODS)
def test_blank_and_textureless_frames_flagged(method):
    blank = np.full((360, 640, 3), 128, np.uint8)
    ramp = np.tile(np.linspace(40, 200, 640).astype(np.uint8), (360, 1))  # smooth: no 2-D texture
    for a, b in ((blank, blank), (ramp, ramp), (blank, texture((360, 640)))):
        H, info = em.estimate_homography(a, b, method=method)
        assert not info.reliable and info.reason
        np.testing.assert_array_equal(H, np.eye(3))


def test_unrelated_frames_flagged(tex):
    for method in ("ncc", "hybrid"):
        _, info = em.estimate_homography(tex, texture(seed=11), method=method)
        assert not info.reliable, method


def test_unreliable_returns_prior_when_given():
    blank = np.zeros((240, 320), np.uint8)
    prior = np.array([[1, 0, 3.0], [0, 1, -2.0], [0, 0, 1]])
    H, info = em.estimate_homography(blank, blank, prior=prior)
    assert not info.reliable
    np.testing.assert_allclose(H, prior)


# ------------------------------------------------------------------ EgoMotion

def _sequence(n=5, shape=(360, 480), seed=0):
    """Frames cut from a large canvas by known canvas->frame homographies G_k."""
    canvas = texture((700, 900), seed=seed)
    rng = np.random.default_rng(seed)
    Gs, frames = [], []
    for k in range(n):
        a = np.radians(1.5 * k)
        c, s = np.cos(a), np.sin(a)
        # Frame pixel p shows canvas point C p: origin drifts by (25, 12) px per frame, slight rotation/zoom.
        z = 1.0 + 0.01 * k
        C = np.array([[z * c, -z * s, 150 + 25 * k + rng.uniform(-2, 2)],
                      [z * s, z * c, 120 + 12 * k + rng.uniform(-2, 2)], [0, 0, 1]])
        G = np.linalg.inv(C)  # canvas -> frame
        Gs.append(G)
        frames.append(cv2.warpPerspective(canvas, G, (shape[1], shape[0]), flags=cv2.INTER_LINEAR))
    return frames, Gs


@pytest.mark.parametrize("method", ["ncc", "hybrid"])
def test_egomotion_accumulates_known_motion(method):
    frames, Gs = _sequence()
    ego = em.EgoMotion(method=method)
    m0 = ego.update(frames[0])
    assert isinstance(m0, em.CameraMotion) and m0.frame_index == 0 and m0.is_new_reference
    np.testing.assert_array_equal(m0.H_prev_to_cur, np.eye(3))
    assert not m0.reliable and "first frame" in m0.info.reason
    for k in range(1, len(frames)):
        m = ego.update(frames[k])
        assert m.reliable and m.info.reliable, (k, m.info)
        assert m.frame_index == k and m.reference_index == 0 and not m.is_new_reference
        assert m.info.used_prior == (k > 1)  # the previous H is the prior from the second pair on
        H_true = Gs[k] @ np.linalg.inv(Gs[k - 1])
        assert em.corner_error_px(m.H_prev_to_cur, H_true, frames[0].shape) < 0.5
        assert em.corner_error_px(m.H_ref_to_cur, Gs[k] @ np.linalg.inv(Gs[0]), frames[0].shape) < 1.0
        np.testing.assert_array_equal(m.H_ref_to_cur, ego.H_ref_to_cur)
    assert ego.resets == 0 and ego.reference_index == 0 and ego.frame_index == len(frames) - 1
    # a CameraMotion is a snapshot: later frames do not change it
    before = m.H_ref_to_cur.copy()
    ego.update(frames[0])
    np.testing.assert_array_equal(m.H_ref_to_cur, before)


def test_egomotion_resets_on_blank_frame_and_restarts():
    frames, Gs = _sequence(6)
    blank = np.zeros_like(frames[0])
    ego = em.EgoMotion(method="ncc")
    ego.update(frames[0])
    ego.update(frames[1])
    m = ego.update(blank)  # frame 2: camera blinded
    assert not m.reliable and ego.resets == 1 and m.reference_index == 2 and m.is_new_reference
    np.testing.assert_array_equal(m.H_prev_to_cur, np.eye(3))
    np.testing.assert_array_equal(m.H_ref_to_cur, np.eye(3))
    m = ego.update(frames[3])  # blank -> textured: still unknown, new reference at frame 3
    assert not m.reliable and ego.resets == 2 and m.reference_index == 3
    for k in (4, 5):
        m = ego.update(frames[k])
        assert m.reliable and not m.info.used_prior if k == 4 else m.reliable
    assert em.corner_error_px(m.H_ref_to_cur, Gs[5] @ np.linalg.inv(Gs[3]), frames[0].shape) < 1.0
    with pytest.raises(SafelandError, match="reset"):
        ego.update(frames[0][:200])
    ego.reset()
    assert ego.frame_index == -1 and ego.resets == 0
    assert "first frame" in ego.update(frames[0][:200]).info.reason


def test_egomotion_uses_masks_of_both_frames():
    frames, Gs = _sequence(3)
    other = texture(frames[0].shape[:2], seed=9)
    f = [x.copy() for x in frames]
    # A large mover drifts 20 px per frame against the ground.
    boxes = [np.array([[60 + 20 * k, 60, 280 + 20 * k, 280]]) for k in range(3)]
    for k in range(3):
        x0, y0, x1, y1 = boxes[k][0]
        f[k][y0:y1, x0:x1] = other[60:280, 60:280]
    ego, ego_unmasked = em.EgoMotion(method="ncc"), em.EgoMotion(method="ncc")
    for k in range(3):
        m = ego.update(f[k], em.boxes_to_mask(boxes[k], f[k].shape[:2], pad_px=3))
        m_unmasked = ego_unmasked.update(f[k])
    assert m.reliable
    H_true = Gs[2] @ np.linalg.inv(Gs[0])
    assert em.corner_error_px(m.H_ref_to_cur, H_true, f[0].shape) < 1.0
    assert em.corner_error_px(m_unmasked.H_ref_to_cur, H_true, f[0].shape) > 10.0  # measured ~106 px
    # sequence_motion: the same loop, with the movers given as boxes (padded by pad_px)
    seq = list(em.sequence_motion(f, boxes, method="ncc", pad_px=3))
    assert [s.frame_index for s in seq] == [0, 1, 2] and seq[2].reliable
    np.testing.assert_array_equal(seq[2].H_ref_to_cur, m.H_ref_to_cur)
    with pytest.raises(SafelandError, match="fewer entries than frames"):
        list(em.sequence_motion(f, boxes[:2], method="ncc"))


def test_egomotion_bad_method():
    with pytest.raises(SafelandError, match="method"):
        em.EgoMotion(method="akaze")


# ------------------------------------------------------------------ helpers, hand cases

def test_map_points_hand_cases():
    T = np.array([[2, 0, 5], [0, 3, -1], [0, 0, 1]], float)
    np.testing.assert_allclose(em.map_points(T, [[0, 0], [1, 2]]), [[5, -1], [7, 5]])
    P = np.array([[1, 0, 0], [0, 1, 0], [0.5, 0, 1]], float)  # w = 0.5 x + 1
    np.testing.assert_allclose(em.map_points(P, [[2, 4]]), [[1, 2]])
    assert np.isnan(em.map_points(P, [[-2, 0]])).all()  # on the horizon line w = 0
    assert em.map_points(T, np.zeros((0, 2))).shape == (0, 2)
    with pytest.raises(SafelandError, match=r"\(N, 2\)"):
        em.map_points(T, [1, 2, 3])
    with pytest.raises(SafelandError, match="3x3"):
        em.map_points(np.eye(2), [[0, 0]])


def test_map_boxes_hand_cases():
    R90 = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)  # (x, y) -> (-y, x)
    np.testing.assert_allclose(em.map_boxes(R90, [[0, 0, 2, 1]]), [[-1, 0, 0, 2]])
    T = np.array([[1, 0, 10], [0, 1, 20], [0, 0, 1]], float)
    np.testing.assert_allclose(em.map_boxes(T, [[1, 2, 3, 4], [0, 0, 0, 0]]), [[11, 22, 13, 24], [10, 20, 10, 20]])
    with pytest.raises(SafelandError, match="x1 <= x2"):
        em.map_boxes(T, [[3, 0, 1, 1]])


def test_boxes_to_mask_hand_cases():
    m = em.boxes_to_mask([[1, 1, 2, 2]], (5, 6))
    expect = np.zeros((5, 6), bool)
    expect[1:3, 1:3] = True
    np.testing.assert_array_equal(m, expect)
    m = em.boxes_to_mask([[1, 1, 2, 2], [4.5, -3, 9, 0.2]], (5, 6), pad_px=1)
    expect = np.zeros((5, 6), bool)
    expect[0:4, 0:4] = True
    expect[0:2, 4:6] = True  # x in [3.5, 10] -> cols 4, 5; y in [-4, 1.2] -> rows 0, 1
    np.testing.assert_array_equal(m, expect)
    assert not em.boxes_to_mask(np.zeros((0, 4)), (3, 3)).any()
    with pytest.raises(SafelandError, match="pad_px"):
        em.boxes_to_mask([[0, 0, 1, 1]], (3, 3), pad_px=-1)


def test_warp_map_nearest_bilinear_and_nodata():
    ranks = np.array([[0, 1, 2, 3], [4, 0, 1, 2], [3, 4, 0, 1]], np.uint8)
    T = np.array([[1, 0, 1], [0, 1, 0], [0, 0, 1]], float)  # one pixel right
    out = em.warp_map(ranks, T, (3, 4), nodata=255)
    np.testing.assert_array_equal(out[:, 0], [255, 255, 255])
    np.testing.assert_array_equal(out[:, 1:], ranks[:, :3])
    half = np.array([[1, 0, 0.5], [0, 1, 0], [0, 0, 1]], float)
    assert set(np.unique(em.warp_map(ranks, half, (3, 4), nodata=255))) <= {0, 1, 2, 3, 4, 255}  # nearest
    score = np.array([[0.0, 1.0, 0.0, 1.0]] * 2, np.float32)
    s = em.warp_map(score, half, (2, 4), nodata=np.nan)
    assert s.dtype == np.float32
    np.testing.assert_allclose(s[:, 1:], 0.5)  # halfway between neighbours
    assert np.isnan(s[:, 0]).all()
    rgb = np.dstack([ranks, ranks + 10, ranks + 20])
    np.testing.assert_array_equal(em.warp_map(rgb, T, (3, 4))[:, 1:, 2], ranks[:, :3] + 20)
    big = ranks.astype(np.int64) * 10 ** 10
    out64 = em.warp_map(big, T, (3, 4), nodata=-1)
    assert out64.dtype == np.int64 and (out64[:, 1:] == big[:, :3]).all() and (out64[:, 0] == -1).all()
    b = em.warp_map(ranks > 2, T, (3, 4))
    assert b.dtype == bool and (b[:, 1:] == (ranks[:, :3] > 2)).all()
    np.testing.assert_array_equal(em.warp_map(ranks, np.eye(3), (2, 2)), ranks[:2, :2])
    with pytest.raises(SafelandError, match="interpolation"):
        em.warp_map(ranks, T, (3, 4), interpolation="cubic")
    with pytest.raises(SafelandError, match="out_shape"):
        em.warp_map(ranks, T, (0, 4))


def test_scale_homography_round_trip():
    H = em.random_homography((720, 1280), np.random.default_rng(0))
    Hs = geometry._to_scaled(H, 0.5, 0.5)
    np.testing.assert_allclose(geometry._scale_homography(Hs, 0.5, 0.5), H, atol=1e-9)
    # a pixel centre maps consistently: x_s = s (x + 0.5) - 0.5
    p = np.array([[100.0, 200.0]])
    q_full = em.map_points(H, p)
    q_small = em.map_points(Hs, 0.5 * (p + 0.5) - 0.5)
    np.testing.assert_allclose(q_small, 0.5 * (q_full + 0.5) - 0.5, atol=1e-9)


# ------------------------------------------------------------------ bad inputs

def test_bad_inputs_raise_clear_errors(tex):
    with pytest.raises(SafelandError, match="frame sizes differ"):
        em.estimate_homography(tex, tex[:400])
    with pytest.raises(SafelandError, match="uint8"):
        em.estimate_homography(tex.astype(np.float32), tex)
    with pytest.raises(SafelandError, match="method"):
        em.estimate_homography(tex, tex, method="magic")
    with pytest.raises(SafelandError, match="mask"):
        em.estimate_homography(tex, tex, mask=np.zeros((10, 10), bool))
    with pytest.raises(SafelandError, match="prior"):
        em.estimate_homography(tex, tex, prior=np.eye(2))
    with pytest.raises(SafelandError, match="too small"):
        em.estimate_homography(tex[:20, :20], tex[:20, :20])
    with pytest.raises(SafelandError, match="shape"):
        em.estimate_homography(np.zeros((40, 40, 4), np.uint8), np.zeros((40, 40, 4), np.uint8))


# ------------------------------------------------------------------ CLI

def test_cli_egomotion(tmp_path, tex, capsys):
    Ht = em.random_homography(tex.shape, np.random.default_rng(4))
    pa, pb = tmp_path / "a.png", tmp_path / "b.png"
    write_png(pa, tex)
    write_png(pb, warp(tex, Ht))
    out_json, out_png = tmp_path / "h.json", tmp_path / "w.png"
    rc = main(["egomotion", str(pa), str(pb), "--method", "ncc", "--json", str(out_json), "--warp", str(out_png)])
    assert rc == 0
    assert "reliable" in capsys.readouterr().out
    d = json.loads(out_json.read_text())
    assert d["reliable"] and d["method"] == "ncc" and d["n_inliers"] >= 12
    assert em.corner_error_px(np.array(d["H"]), Ht, tex.shape) < 0.5
    assert read_image(out_png).shape == tex.shape
    # masks from files
    mask = np.zeros(tex.shape[:2], np.uint8)
    mask[:100, :100] = 255
    pm = tmp_path / "m.png"
    write_png(pm, mask)
    assert main(["egomotion", str(pa), str(pb), "--mask-a", str(pm), "--mask-b", str(pm)]) == 0


def test_cli_egomotion_errors(tmp_path, tex, capsys):
    pa, small = tmp_path / "a.png", tmp_path / "s.png"
    write_png(pa, tex)
    write_png(small, tex[:200, :300])
    assert main(["egomotion", str(pa), str(small)]) == 2
    assert "frame sizes differ" in capsys.readouterr().err
    assert main(["egomotion", str(pa), str(tmp_path / "missing.png")]) == 2
    assert main(["egomotion", str(pa), str(pa), "--method", "magic"]) == 2
    assert main(["egomotion", str(pa), str(pa), "--mask-a", str(small)]) == 2
    blank = tmp_path / "blank.png"
    write_png(blank, np.zeros_like(tex))
    assert main(["egomotion", str(blank), str(blank)]) == 1  # runs, but the estimate is unreliable
    assert "UNRELIABLE" in capsys.readouterr().out
