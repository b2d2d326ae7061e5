"""Landing-safety benchmark: counting on a small synthetic case with a fake predictor, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from safeland.errors import SafelandError
from safeland.landing import LandingSpec, evaluate_landing, judge_site
from safeland.types import IGNORE, SafetyMap

H, W = 100, 100


def _case():
    """Five images: (GT ranks, predicted ranks) with known outcomes for a 20 px footprint (radius 10)."""
    vs = np.full((H, W), 4, np.uint8)
    vu = np.zeros((H, W), np.uint8)
    ms = np.full((H, W), 2, np.uint8)
    corner = vu.copy()
    yy, xx = np.mgrid[:H, :W]
    corner[(xx - 25) ** 2 + (yy - 25) ** 2 <= 20 ** 2] = 4   # one safe disc at the top left
    return [
        (vs, vs),        # 1: all safe, model right          -> model safe, oracle safe, centre safe
        (corner, corner),  # 2: safe corner only, model right -> model safe, oracle safe, centre UNSAFE
        (vu, vs),        # 3: all VU, model says safe         -> model UNSAFE, oracle refuses, centre UNSAFE
        (ms, vs),        # 4: all MS, model says safe         -> model NEAR MISS, oracle refuses, centre near miss
        (vs, vu),        # 5: all safe, model says unsafe     -> model refuses, oracle safe, centre safe
    ]


def _samples_and_predictor():
    case = _case()
    samples = []
    for i, (gt, _) in enumerate(case):
        rgb = np.full((H, W, 3), i, np.uint8)  # the fake predictor reads the image index from the pixels
        samples.append((rgb, gt, f"img{i + 1}"))

    def predict(rgb):
        return SafetyMap.from_ranks(case[int(rgb[0, 0, 0])][1])
    return samples, predict


def test_benchmark_counts_by_hand():
    samples, predict = _samples_and_predictor()
    res = evaluate_landing(predict, samples, LandingSpec(footprint_px=20), label_map=None, progress=False,
                           per_image=True)
    m, o, c = res["model"], res["oracle"], res["center"]
    assert m["n_images"] == o["n_images"] == c["n_images"] == 5
    # Model: lands on 1, 2, 3, 4; unsafe on 3, near miss on 4, refuses 5.
    assert (m["n_landings"], m["n_unsafe_landings"], m["n_near_misses"], m["n_refusals"]) == (4, 1, 1, 1)
    assert m["unsafe_landing_rate"] == 0.25 and m["near_miss_rate"] == 0.25 and m["refusal_rate"] == 0.2
    # GT admits a site on 1, 2, 5; the model lands on 1 and 2 of those.
    assert m["availability"] == 0.4 and o["availability"] == 0.6
    assert res["availability_vs_oracle"] == pytest.approx(2 / 3, abs=1e-6)
    assert m["mean_gt_rank_in_site"] == pytest.approx((4 + 4 + 0 + 2) / 4)
    # Oracle: lands on 1, 2, 5, always safely.
    assert (o["n_landings"], o["n_unsafe_landings"], o["n_near_misses"], o["n_refusals"]) == (3, 0, 0, 2)
    assert o["unsafe_landing_rate"] == 0.0 and o["refusal_rate"] == 0.4 and o["mean_gt_rank_in_site"] == 4.0
    # Centre: always lands; unsafe on 2 and 3, near miss on 4.
    assert (c["n_landings"], c["n_unsafe_landings"], c["n_near_misses"], c["n_refusals"]) == (5, 2, 1, 0)
    assert c["unsafe_landing_rate"] == 0.4 and c["availability"] == 0.6
    assert c["mean_gt_rank_in_site"] == pytest.approx((4 + 0 + 0 + 2 + 4) / 5)
    # The top-level keys are the model's.
    for k in ("n_images", "unsafe_landing_rate", "near_miss_rate", "refusal_rate", "availability",
              "mean_gt_rank_in_site"):
        assert res[k] == m[k]
    rec = {r["image"]: r for r in res["per_image"]}
    assert rec["img2"]["model"]["center_px"] == [25.0, 25.0] and rec["img2"]["center"]["unsafe"]
    assert rec["img5"]["model"] is None and rec["img5"]["model_refusal"].startswith("no landable pixel")
    json.dumps(res)  # JSON-ready


def test_judge_site_skips_ignored_pixels_and_oracle_avoids_them():
    gt = np.full((50, 50), 4, np.uint8)
    gt[:, :25] = IGNORE
    v = judge_site(gt, (24.5, 25.0), 10)
    assert not v["unsafe"] and not v["near_miss"] and v["mean_gt_rank"] == 4.0
    assert v["unknown_fraction"] == pytest.approx(0.5, abs=0.05)
    gt[30, 30] = 1
    assert judge_site(gt, (30.0, 30.0), 3)["unsafe"]
    gt[30, 30] = 2
    v = judge_site(gt, (30.0, 30.0), 3)
    assert v["near_miss"] and not v["unsafe"]
    # The oracle never lands on unlabelled ground: an all-ignored GT is a refusal.
    allign = np.full((50, 50), IGNORE, np.uint8)
    res = evaluate_landing(lambda rgb: SafetyMap.from_ranks(np.full((50, 50), 4, np.uint8)),
                           [(np.zeros((50, 50, 3), np.uint8), allign)], LandingSpec(footprint_px=10), progress=False)
    assert res["oracle"]["n_refusals"] == 1 and res["model"]["n_landings"] == 1
    assert res["model"]["mean_gt_rank_in_site"] is None and res["model"]["unsafe_landing_rate"] == 0.0


def test_benchmark_with_label_map_masks_and_bad_inputs(tmp_path):
    from safeland.io import write_png

    # Class-id masks through a built-in label map: AeroScapes road (10) is safe, person (1) very unsafe.
    mask = np.full((60, 80), 10, np.uint8)
    mask[:, :20] = 1
    write_png(tmp_path / "m.png", mask)
    write_png(tmp_path / "i.png", np.zeros((60, 80, 3), np.uint8))
    from safeland.labels import to_ranks
    gt = to_ranks(mask, "aeroscapes")
    res = evaluate_landing(lambda rgb: SafetyMap.from_ranks(gt), [(tmp_path / "i.png", tmp_path / "m.png")],
                           LandingSpec(footprint_px=30), label_map="aeroscapes", progress=False)
    assert res["model"]["unsafe_landing_rate"] == 0.0 and res["oracle"]["n_landings"] == 1
    with pytest.raises(SafelandError, match="no samples"):
        evaluate_landing(lambda rgb: None, [], LandingSpec(footprint_px=10), progress=False)
    with pytest.raises(SafelandError, match="SafetyMap"):
        evaluate_landing(lambda rgb: SafetyMap.from_ranks(np.full((5, 5), 4, np.uint8)),
                         [(np.zeros((60, 80, 3), np.uint8), gt)], LandingSpec(footprint_px=10), progress=False)


def test_evaluate_landing_cli_in_process(tmp_path, monkeypatch, capsys):
    import safeland.training.datasets as datasets
    import safeland.static.predictor as inference
    from safeland.cli import main

    samples, predict = _samples_and_predictor()
    # AeroScapes class ids for the GT: road (10) = safe, construction (8) = moderately safe, background (0) = VU.
    ids = np.array([0, 0, 8, 10, 10], np.uint8)
    samples = [(rgb, ids[gt], name) for rgb, gt, name in samples]

    class FakeReader:
        default_label_map = "aeroscapes"

        def samples(self, split):
            assert split == "test"
            return samples

    class FakePredictor:
        @classmethod
        def load(cls, model, backend="torch", device="cpu", threads=None, **kw):
            p = cls()
            p.predict = predict
            p.name = model
            return p

        def predict_with_cautious(self, rgb, dfi=None, zooms=(1, 2), needed=None):
            # --zoom-tiles needed: merge of the 1x and 2x passes, the 2x one only where the 1x map is landable
            zoom_calls.append(zooms)
            m = predict(rgb)
            assert needed is not None and needed(m).dtype == bool
            return m, m

        def predict_checked(self, rgb, dfi=None, zooms=(1, 2), views=(), max_disagreement=0.25, needed=None,
                            members=()):
            checks.append((zooms, views, max_disagreement, tuple(m.name for m in members)))
            m = predict(rgb)
            return m, m

        def for_ground_scale(self, factor):
            scales.append(factor)
            return self

        def cautious_passes(self, rgb, dfi=None, zooms=(1, 2)):
            # the CLI's default (--zoom-tiles sites): the finer passes where the chosen sites read the map
            zoom_calls.append(zooms)
            return FakePasses(predict(rgb))

    class FakePasses:  # a 2x pass that changes nothing, already run everywhere
        def __init__(self, m):
            self.first, self.shape, self.exact = m, m.shape, np.ones(m.shape, bool)
            self.tiles_run = self.tiles_total = 0

        def merged(self):
            return self.first

        def require(self, region):
            return 0

    zoom_calls, checks, scales = [], [], []

    monkeypatch.setattr(datasets, "create_reader", lambda name, root: FakeReader(), raising=False)
    monkeypatch.setattr(inference, "Predictor", FakePredictor)
    out = tmp_path / "landing.json"
    rc = main(["evaluate-landing", "--model", "fake", "--dataset", "synthetic", "--root", str(tmp_path),
               "--footprint-px", "20", "--json", str(out), "--no-progress"])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["model"]["unsafe_landing_rate"] == 0.25 and doc["center"]["n_unsafe_landings"] == 2
    assert doc["model"]["mean_gt_rank_in_site"] == pytest.approx((3 + 3 + 0 + 2) / 4)
    assert doc["dataset"] == "synthetic" and len(doc["per_image"]) == 5
    assert doc["zooms"] == [1.0, 2.0] and zoom_calls == [(1.0, 2.0)] * 5
    assert "oracle" in capsys.readouterr().out
    assert doc["disagreement_check"] is None and doc["ground_scale"] == 1.0 and scales == [1.0]
    # --max-disagreement runs Predictor.predict_checked with the --check-views; --ground-scale reaches the
    # predictor (for_ground_scale) and the benchmark
    assert main(["evaluate-landing", "--model", "fake", "--dataset", "synthetic", "--root", str(tmp_path),
                 "--footprint-px", "20", "--json", str(out), "--overwrite", "--no-progress",
                 "--max-disagreement", "0.3", "--check-views", "flip"]) == 0
    doc = json.loads(out.read_text())
    assert checks == [((1.0, 2.0), ("flip",), 0.3, ())] * 5
    assert doc["disagreement_check"] == {"max_disagreement": 0.3, "views": ["flip"]}
    # --check-models: the ensemble members join the check, each seeing the photos at the --ground-scale
    checks.clear()
    scales.clear()
    assert main(["evaluate-landing", "--model", "fake", "--dataset", "synthetic", "--root", str(tmp_path),
                 "--footprint-px", "20", "--json", str(out), "--overwrite", "--no-progress",
                 "--max-disagreement", "0.3", "--check-views", "none", "--check-models", "m2,m3"]) == 0
    assert checks == [((1.0, 2.0), (), 0.3, ("m2", "m3"))] * 5 and scales == [1.0] * 3
    assert json.loads(out.read_text())["disagreement_check"] == {"max_disagreement": 0.3, "views": [],
                                                                 "models": ["m2", "m3"]}
    assert main(["evaluate-landing", "--model", "fake", "--dataset", "synthetic", "--root", str(tmp_path),
                 "--footprint-px", "20", "--json", str(tmp_path / "no.json"), "--check-models", "m2"]) == 2
    assert "--max-disagreement" in capsys.readouterr().err and not (tmp_path / "no.json").exists()
    assert main(["evaluate-landing", "--dataset", "x", "--root", str(tmp_path), "--max-disagreement", "0.3",
                 "--check-views", "flip,mirror"]) == 2
    assert "--check-views" in capsys.readouterr().err
    # --zoom-tiles needed goes through predict_with_cautious, with the same figures
    out2 = tmp_path / "landing_needed.json"
    assert main(["evaluate-landing", "--model", "fake", "--dataset", "synthetic", "--root", str(tmp_path),
                 "--footprint-px", "20", "--json", str(out2), "--no-progress", "--zoom-tiles", "needed"]) == 0
    assert json.loads(out2.read_text())["model"] == doc["model"] and len(zoom_calls) == 10
    # --zooms 1 is the single pass (predict); a bad list is one clear error.
    assert main(["evaluate-landing", "--dataset", "x", "--root", str(tmp_path), "--footprint-px", "20",
                 "--zooms", "1", "--no-progress"]) == 0 and len(zoom_calls) == 10
    capsys.readouterr()
    assert main(["evaluate-landing", "--dataset", "x", "--root", str(tmp_path), "--zooms", "1,x"]) == 2
    assert "--zooms" in capsys.readouterr().err
    # Conflicting footprint options exit 2 with one line, no traceback.
    rc = main(["evaluate-landing", "--dataset", "x", "--root", str(tmp_path), "--footprint-px", "20",
               "--gsd-m", "0.02"])
    err = capsys.readouterr().err
    assert rc == 2 and "not both" in err and "Traceback" not in err


def test_ground_scale_shows_the_model_a_smaller_photo_and_judges_on_the_photo():
    """At ground scale 0.5 the model gets the 50x50 photo and a 10 px footprint; its site is mapped back to
    the 100x100 photo and judged there with the 20 px footprint, beside the unchanged oracle and centre."""
    from safeland.landing.benchmark import rescale_photo, scaled_spec

    gt = np.zeros((H, W), np.uint8)
    yy, xx = np.mgrid[:H, :W]
    gt[(xx - 69.5) ** 2 + (yy - 29.5) ** 2 <= 20 ** 2] = 4  # one safe disc, centre (69.5, 29.5)
    seen = []

    def predict(rgb):
        seen.append(rgb.shape)
        small = rescale_photo(gt[..., None].repeat(3, 2), 0.5)[..., 0]  # the GT, as the model sees it
        return SafetyMap.from_ranks(small)

    res = evaluate_landing(predict, [(np.zeros((H, W, 3), np.uint8), gt, "a")], LandingSpec(footprint_px=20),
                           progress=False, per_image=True, ground_scale=0.5)
    assert seen == [(50, 50, 3)] and res["ground_scale"] == 0.5
    rec = res["per_image"][0]
    cx, cy = rec["model"]["center_px"]
    assert abs(cx - 69.5) <= 2 and abs(cy - 29.5) <= 2 and not rec["model"]["unsafe"]
    assert res["footprint"]["radius_px"] == 10.0 and res["oracle"]["n_landings"] == 1
    assert scaled_spec(LandingSpec(gsd_m=0.02), 0.25).gsd_m == pytest.approx(0.08)
    assert scaled_spec(LandingSpec(footprint_px=20), 0.5).footprint_px == 10
    with pytest.raises(SafelandError, match="ground-scale"):
        evaluate_landing(predict, [(np.zeros((H, W, 3), np.uint8), gt)], LandingSpec(footprint_px=20),
                         progress=False, ground_scale=-1)


@pytest.mark.parametrize("fixture", ["semantic_drone_root", "aeroscapes_root"])
def test_real_ground_truth_as_prediction(fixture, request):
    """A perfect predictor (GT ranks as the map) never lands unsafely and lands wherever the oracle does."""
    from safeland.training.datasets import create_reader
    from safeland.labels import to_ranks

    root = request.getfixturevalue(fixture)
    reader = create_reader(fixture.replace("_root", ""), root)
    samples = reader.samples("test")[:2]
    gts = {str(s.image_path): to_ranks(s.mask_path, reader.default_label_map) for s in samples}
    order = iter(str(s.image_path) for s in samples)

    def perfect(rgb):
        return SafetyMap.from_ranks(gts[next(order)])

    res = evaluate_landing(perfect, samples, LandingSpec(gsd_m=0.02), label_map=reader.default_label_map,
                           progress=False, per_image=True)
    assert res["model"]["n_images"] == 2
    assert res["model"]["unsafe_landing_rate"] in (0.0, None) and res["model"]["near_miss_rate"] in (0.0, None)
    assert res["model"]["availability"] == res["oracle"]["availability"]
    for rec in res["per_image"]:
        if rec["model"] is not None:
            gt = gts[next(str(s.image_path) for s in samples if s.id == rec["image"])]
            c = rec["model"]["center_px"]
            assert gt[int(c[1]), int(c[0])] >= 3  # the chosen centre is safe ground
