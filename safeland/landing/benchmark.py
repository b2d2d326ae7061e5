"""Landing-safety benchmark: choose a site on the predicted map, judge it on the ground-truth ranks.

Three policies run on the same images with the same footprint:
- `model`: the top site of `select_sites` on the predicted SafetyMap (or its refusal);
- `oracle`: the top site of `select_sites` on the ground-truth ranks (ignored GT pixels = unknown = unsafe,
  so the oracle never lands on unlabelled ground);
- `center`: a disc at the image centre, always (the naive "land straight down" policy).

A chosen disc is judged on the GT ranks of the pixel centres inside it (the same disc `select_sites` keeps
clear). Ignored GT pixels (255) inside a disc are not evidence either way and are skipped; a disc touching any
very unsafe / unsafe GT pixel is an unsafe landing, else one touching a moderately safe pixel is a near miss.

Keys per policy:
    n_images, n_landings, n_refusals, n_unsafe_landings, n_near_misses,
    unsafe_landing_rate  = n_unsafe_landings / n_landings  (per landing; None when the policy never lands),
    near_miss_rate       = n_near_misses / n_landings,
    refusal_rate         = n_refusals / n_images,
    availability         = images where the GT admits a site (the oracle lands) and the policy lands / n_images,
    mean_gt_rank_in_site = mean over landings of the mean known GT rank (0..4) inside the disc.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from safeland.errors import SafelandError
from safeland.landing.selection import disc_mask, select_sites
from safeland.landing.spec import LandingSpec
from safeland.types import IGNORE, SafetyMap

POLICIES = ("model", "oracle", "center")
KEYS = ("n_images", "unsafe_landing_rate", "near_miss_rate", "refusal_rate", "availability",
        "mean_gt_rank_in_site")


def judge_site(gt_ranks: np.ndarray, center_px: tuple[float, float], radius_px: float) -> dict:
    """Judge one landing disc on ground-truth ranks.

    Args:
        gt_ranks: uint8 (H, W) GT ranks 0..4, 255 = ignored.
        center_px: disc centre (x, y) in pixels.
        radius_px: disc radius in pixels (> 0).

    Returns:
        {"unsafe": bool, "near_miss": bool, "mean_gt_rank": float | None, "unknown_fraction": float}.
    """
    region = disc_mask(gt_ranks.shape, center_px, radius_px)
    vals = gt_ranks[region]
    if vals.size == 0:
        raise SafelandError(f"the landing disc at {center_px} (radius {radius_px} px) lies outside the image")
    known = vals[vals != IGNORE]
    unsafe = bool((known <= 1).any())
    near = (not unsafe) and bool((known == 2).any())
    return {"unsafe": unsafe, "near_miss": near,
            "mean_gt_rank": float(known.mean()) if known.size else None,
            "unknown_fraction": float(1.0 - known.size / vals.size)}


class _Tally:
    def __init__(self) -> None:
        self.n = self.landings = self.refusals = self.unsafe = self.near = self.available = 0
        self.rank_sum = 0.0
        self.rank_n = 0

    def add(self, verdict: dict | None, oracle_lands: bool) -> None:
        self.n += 1
        if verdict is None:
            self.refusals += 1
            return
        self.landings += 1
        self.unsafe += verdict["unsafe"]
        self.near += verdict["near_miss"]
        self.available += oracle_lands
        if verdict["mean_gt_rank"] is not None:
            self.rank_sum += verdict["mean_gt_rank"]
            self.rank_n += 1

    def result(self) -> dict:
        def ratio(a, b):
            return None if b == 0 else round(a / b, 6)
        return {"n_images": self.n, "unsafe_landing_rate": ratio(self.unsafe, self.landings),
                "near_miss_rate": ratio(self.near, self.landings), "refusal_rate": ratio(self.refusals, self.n),
                "availability": ratio(self.available, self.n),
                "mean_gt_rank_in_site": ratio(self.rank_sum, self.rank_n),
                "n_landings": self.landings, "n_refusals": self.refusals, "n_unsafe_landings": self.unsafe,
                "n_near_misses": self.near}


def _load(sample, label_map) -> tuple[str, np.ndarray, np.ndarray]:
    """(name, rgb uint8 (H,W,3), gt ranks uint8 (H,W)) from a tuple (image, mask[, name]) or a Sample."""
    from safeland.io import read_image

    if isinstance(sample, (tuple, list)):
        image, mask = sample[0], sample[1]
        name = str(sample[2]) if len(sample) > 2 else ""
    else:
        image = next((getattr(sample, a) for a in ("image_path", "image") if getattr(sample, a, None) is not None),
                     None)
        mask = next((getattr(sample, a) for a in ("mask_path", "mask", "label_path", "label")
                     if getattr(sample, a, None) is not None), None)
        if image is None or mask is None:
            raise SafelandError(f"sample {sample!r} has no image and mask paths; pass (image, mask) pairs")
        name = str(getattr(sample, "name", "") or getattr(sample, "id", "") or "")
    if isinstance(image, (str, os.PathLike)):
        name = name or Path(image).stem
        image = read_image(image)
    rgb = np.asarray(image)
    if isinstance(mask, np.ndarray) and mask.dtype == np.uint8 and mask.ndim == 2 and label_map is None:
        gt = mask  # already ranks
    else:
        if label_map is None:
            raise SafelandError("the ground-truth masks need a label map: pass label_map (or use the dataset's own)")
        from safeland.labels import to_ranks
        gt = to_ranks(mask, label_map, levels=5, source=str(sample[1]) if isinstance(sample, (tuple, list))
                      and isinstance(sample[1], (str, os.PathLike)) else None)
    if gt.shape != rgb.shape[:2]:
        raise SafelandError(f"{name or 'sample'}: mask size {gt.shape[::-1]} differs from image size "
                            f"{rgb.shape[1::-1]}")
    return name, rgb, gt


def scaled_spec(spec: LandingSpec, factor: float) -> LandingSpec:
    """The same footprint on a photo resized by `factor` (its m/px divided by `factor`, or its px footprint
    multiplied by it)."""
    if factor == 1.0:
        return spec
    if spec.gsd_m is not None:
        return replace(spec, gsd_m=spec.gsd_m / factor)
    if spec.footprint_px is not None:
        return replace(spec, footprint_px=spec.footprint_px * factor)
    raise SafelandError("a ground-scale factor needs a nadir spec with gsd_m or footprint_px")


def rescale_photo(rgb: np.ndarray, factor: float) -> np.ndarray:
    """`rgb` resized by `factor` (area averaging when shrinking): the photo a camera with a `1/factor` x
    coarser ground resolution would take of the same ground."""
    import cv2

    if factor == 1.0:
        return rgb
    h, w = rgb.shape[:2]
    size = (max(8, int(round(w * factor))), max(8, int(round(h * factor))))
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR)


def evaluate_landing(predict_fn: Callable[[np.ndarray], SafetyMap], samples: Iterable, spec: LandingSpec,
                     label_map=None, progress: bool = True, per_image: bool = False,
                     ground_scale: float = 1.0) -> dict:
    """Run the landing-safety benchmark (see the module docstring for the policies and keys).

    Args:
        predict_fn: rgb uint8 (H, W, 3) -> SafetyMap at (H, W), e.g. `Predictor.predict`.
        samples: dataset samples (objects with image / mask paths), or (image, mask[, name]) tuples where image
            is a path or uint8 (H, W, 3) array and mask a path, a class-id / colour array, or (with
            label_map=None) a uint8 (H, W) rank array.
        spec: footprint, margin, scale and rule shared by all three policies (camera-free nadir selection:
            `gsd_m` or `footprint_px`); only the top site counts, whatever `spec.top_k` says.
        label_map: LabelMap, built-in name or file turning masks into GT ranks.
        progress: show a tqdm progress bar.
        per_image: add a "per_image" list with every decision.
        ground_scale: the model sees each photo resized by this factor (`rescale_photo`; 0.5 = half the
            pixels per metre, as from twice the altitude) and chooses its site there with the same metric
            footprint (`scaled_spec`); the site is mapped back and judged on the photo's own ground truth,
            where the oracle and centre policies also run (they do not depend on the model's view). Use a
            `predict_fn` made for that scale (`Predictor.for_ground_scale`).

    Returns:
        {"model": {...}, "oracle": {...}, "center": {...}, "footprint": {...}, "mode": ...,
         "availability_vs_oracle": model availability / oracle availability (None if the oracle never lands)}
        with the model's keys also at the top level.
    """
    from tqdm import tqdm

    if not isinstance(spec, LandingSpec):
        raise SafelandError(f"evaluate_landing needs a LandingSpec as spec, got {type(spec).__name__}")
    spec = replace(spec, top_k=1)
    tallies = {p: _Tally() for p in POLICIES}
    records = []
    samples = list(samples)
    if not samples:
        raise SafelandError("the landing benchmark got no samples; check the dataset, its root folder and the split")
    from safeland.static.predictor import positive_factor

    factor = positive_factor(ground_scale)
    model_spec = scaled_spec(spec, factor)
    bar = tqdm(samples, desc="evaluate-landing", unit="img", disable=not progress)
    radius_px = None
    for sample in bar:
        name, rgb, gt = _load(sample, label_map)
        seen = rescale_photo(rgb, factor)
        pred = predict_fn(seen)
        if not isinstance(pred, SafetyMap) or pred.shape != seen.shape[:2]:
            got = pred.shape if isinstance(pred, SafetyMap) else type(pred).__name__
            raise SafelandError(f"{name}: the predictor returned {got}; expected a SafetyMap of {seen.shape[:2]}")
        sel_model = select_sites(pred, model_spec)
        sel_oracle = select_sites(SafetyMap.from_ranks(gt), spec)
        radius_px = sel_oracle.required_radius_px
        oracle_lands = sel_oracle.best is not None
        h, w = gt.shape
        model_c = None
        if sel_model.best is not None:  # pixel centres back to the photo's own pixels
            (cx, cy), (sh, sw) = sel_model.best.center_px, seen.shape[:2]
            model_c = ((cx + 0.5) * w / sw - 0.5, (cy + 0.5) * h / sh - 0.5)
        decisions = {
            "model": model_c,
            "oracle": sel_oracle.best.center_px if sel_oracle.best else None,
            "center": ((w - 1) / 2.0, (h - 1) / 2.0),
        }
        rec = {"image": name, "oracle_lands": oracle_lands, "model_refusal": sel_model.refusal}
        for policy, c in decisions.items():
            verdict = None if c is None else judge_site(gt, c, radius_px)
            tallies[policy].add(verdict, oracle_lands)
            rec[policy] = None if c is None else {"center_px": [round(float(v), 2) for v in c], **verdict}
        records.append(rec)
        m = tallies["model"]
        bar.set_postfix(unsafe=m.unsafe, refused=m.refusals, oracle_avail=tallies["oracle"].available)
    out = {p: t.result() for p, t in tallies.items()}
    oa = out["oracle"]["availability"]
    result = {**{k: out["model"][k] for k in KEYS}, **out,
              "availability_vs_oracle": None if not oa else round(out["model"]["availability"] / oa, 6),
              "mode": spec.mode, "ground_scale": factor, "footprint": {"radius_px": radius_px, "footprint_px": spec.footprint_px,
                                               "footprint_m": spec.footprint_m, "gsd_m": spec.gsd_m,
                                               "margin_m": spec.margin_m}}
    if per_image:
        result["per_image"] = records
    return result
