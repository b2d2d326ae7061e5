"""Helpers inside benchmark scripts that figures in the docs depend on."""

import importlib
import importlib.util
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_val_static_decoding_thresholds():
    """Threshold 0.5 reproduces the shipped decoder; higher thresholds only lower ranks; it restores the decoder."""
    val_static = _load("val_static")
    dec = importlib.import_module("safeland.models.decode")
    original = dec.decode
    logits = {"logits": torch.randn(2, 4, 16, 16, generator=torch.Generator().manual_seed(0)) * 3}
    want = original("ordinal", logits, 5)[1]
    with val_static.decoding_thresholds([0.5] * 4):
        assert torch.equal(dec.decode("ordinal", logits, 5)[1], want)
    with val_static.decoding_thresholds(val_static.parse_thresholds("0.75")):
        cautious = dec.decode("ordinal", logits, 5)[1]
    assert (cautious <= want).all() and (cautious < want).any()
    assert dec.decode is original


def test_val_static_flip_tta_averages_the_mirrored_outputs():
    """The mean of the model's outputs for the image and its mirror image; mirroring the input mirrors it."""
    val_static = _load("val_static")
    from safeland.models import create_model

    model = create_model("or-slznet", mode="rgb", rgb_encoder="plain", pretrained=False).eval()
    tta = val_static.flip_tta(model)
    assert (tta.output_kind, tta.levels, tta.input_mode) == (model.output_kind, model.levels, model.input_mode)
    x = torch.rand(1, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = tta(x)["logits"]
        torch.testing.assert_close(out, torch.flip(tta(torch.flip(x, [-1]))["logits"], [-1]))
        want = 0.5 * (model(x)["logits"] + torch.flip(model(torch.flip(x, [-1]))["logits"], [-1]))
        torch.testing.assert_close(out, want)
        assert not torch.allclose(out, model(x)["logits"])  # strided convolutions are not mirror-symmetric


def test_bench_video_judges_a_landing_by_the_agents_of_the_next_frames():
    """bench_video: a site is intruded when a person/bike/car pixel of this or a later frame (within the horizon,
    the site carried by the camera motion) falls in the footprint; the reference map is lowered where agents go."""
    from types import SimpleNamespace

    import numpy as np

    from safeland.labels import get_label_map
    from safeland.types import LandingSite, SafetyMap

    bench = _load("bench_video")
    shift = np.array([[1, 0, -10.0], [0, 1, 0], [0, 0, 1]])  # the ground moves 10 px left per frame

    def run(agent_frame: int | None):
        out = []
        for k in range(8):
            mask = np.full((90, 160), 10, np.uint8)  # road
            if k == agent_frame:
                x = 80 - 10 * k  # where the site's ground point is at frame k
                mask[40:50, x - 5:x + 5] = 1  # a person on it
            site = LandingSite(center_px=(80.0, 45.0), radius_px=10, score=1, min_rank=4, mean_rank=4, confidence=1.0)
            motion = SimpleNamespace(reference_index=0, H_ref_to_cur=np.linalg.matrix_power(shift, k))
            res = SimpleNamespace(site=site if k == 0 else None, map_scale=1.0, to_frame_px=lambda xy: np.asarray(xy),
                                  map=SafetyMap.from_ranks(np.full((90, 160), 4, np.uint8)), motion=motion)
            out.append({"res": res, "mask": mask})
        return out

    args = SimpleNamespace(footprint_m=0.6, gsd_m=0.03, horizon=5, min_future=2)
    lm = get_label_map("aeroscapes")
    clear, hit, late = (bench.judge(run(a), args, lm) for a in (None, 3, 7))
    assert clear["sites"] == hit["sites"] == 1
    assert (clear["intruded"], hit["intruded"], late["intruded"]) == (0, 1, 0)  # frame 7 is beyond the horizon
    assert hit["wmse"][0] > clear["wmse"][0]  # the all-safe map overestimates where the person will be


def test_val_refusal_replays_predict_checked_from_cached_maps(tmp_path):
    """The threshold sweep of benchmarks/val_refusal.py lands on exactly the map `predict_checked` (and, with
    no threshold, `predict_with_cautious`) makes, so its validation figures are those of the CLI option."""
    import sys

    import numpy as np

    sys.path.insert(0, str(ROOT / "tests"))
    from tiny import write_tiny_checkpoint

    from safeland.static.predictor import Predictor

    val_refusal = _load("val_refusal")
    pred = Predictor.load(write_tiny_checkpoint(tmp_path / "t.pt", resize_short_px=64))
    rgb = np.random.default_rng(2).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    parts = (pred.predict(rgb), pred.predict_views(rgb, views=("flip", 0.5)), pred.predict_zooms(rgb, zooms=(2.0,)))
    for t in (0.00002, 0.5):
        want = pred.predict_checked(rgb, zooms=(1, 2), views=("flip", 0.5), max_disagreement=t)[1]
        got = val_refusal.landing_map(*parts, t)
        np.testing.assert_array_equal(got.ranks, want.ranks)
        np.testing.assert_allclose(got.confidence, want.confidence)
    assert (val_refusal.landing_map(*parts, 0.00002).ranks == 255).any()
    np.testing.assert_array_equal(val_refusal.landing_map(*parts, None).ranks,
                                  pred.predict_with_cautious(rgb, zooms=(1, 2))[1].ranks)
    # an ensemble member's 1x map joins the views (--members), as evaluate-landing --check-models runs it
    member = Predictor.load(write_tiny_checkpoint(tmp_path / "m.pt", resize_short_px=64, seed=1))
    from safeland.static.merge import disagreement

    with_member = (parts[0], parts[1] + pred.predict_members(rgb, members=(member,)), parts[2])
    t = float(np.median(disagreement([parts[0], with_member[1][-1]])))
    want = pred.predict_checked(rgb, zooms=(1, 2), views=("flip", 0.5), max_disagreement=t, members=(member,))[1]
    got = val_refusal.landing_map(*with_member, t)
    np.testing.assert_array_equal(got.ranks, want.ranks)
    assert (got.ranks == 255).sum() > (val_refusal.landing_map(*parts, t).ranks == 255).sum()


def test_ood_features_auroc_and_scores():
    """benchmarks/ood_features.py: the AUROC is 1 for separated scores, 0.5 for identical ones, and both
    density scores rank a far-off feature above the training cloud."""
    ood = _load("ood_features")
    assert ood.auroc(np.array([0.0, 1.0]), np.array([2.0, 3.0])) == 1.0
    assert ood.auroc(np.array([1.0, 2.0]), np.array([1.0, 2.0])) == 0.5
    rng = np.random.default_rng(0)
    train = rng.normal(0, 1, (500, 8)) + 5.0
    near, far = train[:50] + rng.normal(0, 0.1, (50, 8)), -train[:50]
    for score in (ood.gaussian_score(train, 0.05), ood.nearest_score(train, 1)):
        assert ood.auroc(score(near), score(far)) > 0.99


def test_detect_every_tracking_reproduces_the_plain_tracker_and_carries_between_detections(shared_data):
    """docs/video.md's table: through VideoSafety with the detector on every frame the TUD-Campus scores are those
    of the plain ByteTrack run (docs/tracking.md); on every 2nd frame the detector runs half as often and the
    carried tracks keep most of the score."""
    import pytest

    base = shared_data / "tracking" / "mot15_tud"
    if not base.is_dir():
        pytest.skip(f"{base} not found")
    mod = _load("detect_every_tracking")
    seq, det = base / "TUD-Campus", base / "sort_frcnn_dets" / "TUD-Campus" / "det" / "det.txt"
    every1, calls1, n = mod.run(seq, det, 1, "bytetrack")
    every2, calls2, _ = mod.run(seq, det, 2, "bytetrack")
    assert (calls1, calls2) == (n, (n + 1) // 2)
    assert round(100 * every1["MOTA"], 1) == 57.9 and round(100 * every1["IDF1"], 1) == 60.3
    assert every2["MOTA"] > every1["MOTA"] - 0.03 and every2["recall"] > every1["recall"] - 0.03
