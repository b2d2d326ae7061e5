"""Evaluate a safety model on a labelled dataset: pooled rank metrics, AMSE per rank, confusion matrix.

    safeland evaluate --model default --dataset aeroscapes --root ../shared/data/aeroscapes --split test \
        --json out/aeroscapes_test.json

Each image is run through `safeland.static.predictor.Predictor` exactly as `safeland map` runs it (working
resolution of the model, tiling for large images) and compared with the ground-truth ranks at the image's
own resolution. Ground truth comes from the dataset's class masks through a label map (`--label-map`; by
default the reader's exact Table 4.1 map). Pixels whose ground truth is ignored (255) are excluded from every
metric. Metrics are pooled over all pixels of the split (see `safeland.metrics`). For a score model (Ch. 3
regression) the result also holds `score_mae`, `score_mse` and `score_wmse`: its score map against the
ground truth's 3-grade scores (0 / 0.5 / 1, no margin; thesis Table 3.1), over the same valid pixels.

`haze` (e.g. 0.25) hazes that fraction of the images (a seeded subset, Eq. 4.9) before prediction; it needs
depth for every sample (Mid-Air) and fails with a clear message otherwise.
"""

from __future__ import annotations

import numpy as np

from safeland.errors import SafelandError
from safeland.types import check_gsd
from safeland.labels.scales import RANK_ABBREVIATIONS
from safeland.types import RANK_NAMES

KEYS = ("n_images", "miou", "acc", "dice", "mse", "amse")


def evaluate(model="default", dataset: str = "aeroscapes", root=".", *, split: str = "test",
             label_map=None, haze: float = 0.0, backend: str = "torch", scheme: str = "sequence",
             max_images: int | None = None, margin_px: int = 0, progress: bool = True,
             predictor=None, threads: int | None = None, seed: int = 0, per_class: bool = False,
             rank_threshold: float | None = None, ground_scale: float = 1.0,
             gsd_m: float | None = None) -> dict:
    """Evaluate a model on one split of a dataset.

    Args:
        model: "default", a checkpoint path or an .onnx file (ignored when `predictor` is given).
        dataset: reader name (`safeland.training.datasets.READERS`, e.g. aeroscapes, semantic_drone, midair, folder).
        root: dataset folder.
        split: "train", "val", "test" or "all".
        label_map: label map name or file; None = the reader's default (exact Table 4.1 map).
        haze: fraction of images hazed (needs depth).
        backend: "torch" or "onnx".
        scheme: split scheme of the reader ("sequence", "random", "official").
        max_images: evaluate only the first N images of the split.
        margin_px: Ch. 4 unsafe band around very unsafe pixels in the ground truth.
        predictor: an existing `Predictor` to use.
        rank_threshold: decoding threshold of an ordinal model (`Predictor.load`; None = the model's own).
        ground_scale: evaluate at this factor of the photos' ground resolution (0.5 = half the pixels per
            metre, as from twice the altitude): each photo is resized by it (`landing.benchmark.rescale_photo`),
            the predictor's working resolution scaled alike (`Predictor.for_ground_scale`), and the map
            resized back (ranks nearest) to be scored against the photo's own ground truth.
        gsd_m: the photos' ground resolution at 1x in metres per pixel, where known: at `ground_scale` F they
            have gsd_m / F, which the predictor is given (`Predictor.predict(..., gsd_m=)` resamples them to the
            model's working resolution) instead of having its working resolution scaled by F.
        per_class: also break the errors down by the dataset's source classes (which surfaces cause the
            costly errors, e.g. water called ground).

    Returns:
        dict: n_images, miou, acc, dice, mse, mae, amse {very_unsafe..very_safe, total}, iou_per_rank,
        dice_per_rank, n_pixels, confusion (rows = GT), plus dataset, split, label_map, model, haze; and
        score_mae, score_mse, score_wmse for score models; with `per_class`, "per_class": {class name:
        {"rank": its rank in the map, "n_pixels", "amse" (alpha 1, beta 3, over its valid pixels),
        "pred_fraction": share of its pixels predicted at each rank}} for the classes present.
    """
    from tqdm import tqdm

    from safeland.training.datasets import SafetyDataset, create_reader
    from safeland.static.predictor import Predictor
    from safeland.metrics import RankAccumulator

    if not (0.0 <= float(haze) <= 1.0):
        raise SafelandError(f"haze must be a fraction in [0, 1], got {haze}")
    reader = create_reader(dataset, root)
    samples = reader.samples(split, scheme=scheme) if split != "all" else reader.all_samples()
    if not samples:
        raise SafelandError(f"split {split}: the {dataset} dataset at {root} has no images in this split")
    if max_images:
        samples = samples[: int(max_images)]
    if haze > 0:
        missing = [s for s in samples if not s.has_depth]
        if missing:
            raise SafelandError(f"haze needs depth for every image (Eq. 4.9), but {len(missing)} of the {dataset} "
                                f"{split} images have none (first: {missing[0].image_path}); use a dataset "
                                "with depth such as midair, or set `haze` to 0")
    lm = label_map or reader.default_label_map
    from safeland.static.predictor import positive_factor
    from safeland.landing.benchmark import rescale_photo

    factor = positive_factor(ground_scale)
    if predictor is None:
        predictor = Predictor.load(model, backend=backend, threads=threads, rank_threshold=rank_threshold)
    seen_gsd = None if gsd_m is None else check_gsd("gsd_m", gsd_m) / factor
    if seen_gsd is None:
        predictor = predictor.for_ground_scale(factor)
    other = {"trajectory": "a trajectory forecaster: evaluate it on trajectory data (`dataset` eth_ucy, sdd or mot)",
             "detections": "a detector: evaluate it with safeland.dynamic.detect.evaluate (safeland detect-eval)"}
    if predictor.output_kind in other:
        raise SafelandError(f"model {model}: is {other[predictor.output_kind]}, not a safety model")
    with_dfi = predictor.input_mode != "rgb"
    scores = predictor.output_kind == "score"  # score models are also scored on the 3-grade ground truth
    ds = SafetyDataset(samples, lm, levels=5, target="both" if scores else "ranks", with_dfi=with_dfi,
                       haze_fraction=float(haze), margin_px=margin_px, seed=seed)
    acc = RankAccumulator(levels=predictor.levels)
    lm_obj = ds.label_map
    class_cm = {c.name: np.zeros((predictor.levels, predictor.levels), np.int64)
                for c in lm_obj.classes} if per_class else {}
    for i in tqdm(range(len(ds)), desc=f"evaluate {dataset}/{split}", disable=not progress, unit="img"):
        item = ds[i]
        rgb = np.clip(np.rint(item["image"].numpy().transpose(1, 2, 0) * 255.0), 0, 255).astype(np.uint8)
        dfi = item["dfi"].numpy().transpose(1, 2, 0) if with_dfi else None
        if factor != 1.0:  # the photo at another ground scale; its map back onto the photo's own GT
            seen = rescale_photo(rgb, factor)
            smap = _back_to(predictor.predict(seen, None if dfi is None else cv2_resize_like(dfi, seen),
                                              gsd_m=seen_gsd), rgb.shape[:2])
        else:
            smap = predictor.predict(rgb, dfi, gsd_m=seen_gsd)
        acc.update(smap.ranks, item["ranks"].numpy(), pred_score=smap.score if scores else None,
                   gt_score=item["scores"].numpy() if scores else None,
                   valid=item["valid"].numpy() if scores else None)
        if per_class:
            _add_per_class(class_cm, lm_obj, samples[i].mask_path, smap.ranks, item["ranks"].numpy())
    out = acc.compute()
    out.update(dataset=dataset, split=split, label_map=str(getattr(ds.label_map, "name", lm)),
               model=str(model if predictor is None else predictor.name), haze=float(haze), ground_scale=factor,
               gsd_m=seen_gsd, gsd_source="unknown" if seen_gsd is None else "given",
               rank_threshold=float(getattr(predictor, "rank_threshold", 0.5)))
    if per_class:
        out["per_class"] = _per_class_summary(class_cm, lm_obj, predictor.levels)
    return out


def cv2_resize_like(arr: np.ndarray, like: np.ndarray) -> np.ndarray:
    """`arr` (H, W, C) resized (bilinear) to the height and width of `like`."""
    import cv2

    return cv2.resize(arr, (like.shape[1], like.shape[0]), interpolation=cv2.INTER_LINEAR)


def _back_to(smap, shape: tuple[int, int]):
    """A SafetyMap resized to `shape` (h, w): score and confidence bilinear, ranks nearest."""
    import cv2

    from safeland.types import SafetyMap

    size = (shape[1], shape[0])
    lin = {k: None if a is None else cv2.resize(np.asarray(a, np.float32), size, interpolation=cv2.INTER_LINEAR)
           for k, a in (("score", smap.score), ("confidence", smap.confidence))}
    ranks = None if smap.ranks is None else cv2.resize(smap.ranks, size, interpolation=cv2.INTER_NEAREST)
    return SafetyMap(score=lin["score"], ranks=ranks, confidence=lin["confidence"], levels=smap.levels)


def _add_per_class(class_cm: dict, label_map, mask_path, pred_ranks: np.ndarray, gt_ranks: np.ndarray) -> None:
    """Add one image's (GT rank, predicted rank) pairs to the confusion matrix of each source class."""
    from safeland.io import read_label_image
    from safeland.labels import class_pixels
    from safeland.metrics import confusion_matrix

    mask = read_label_image(mask_path)
    for c in label_map.classes:
        sel = class_pixels(mask, c, source=mask_path)
        if sel.any():
            class_cm[c.name] += confusion_matrix(pred_ranks[sel], gt_ranks[sel], levels=len(class_cm[c.name]))


def _per_class_summary(class_cm: dict, label_map, levels: int) -> dict:
    from safeland.metrics import amse_from_confusion

    out = {}
    for c in label_map.classes:
        cm = class_cm[c.name]
        n = int(cm.sum())
        if n:
            out[c.name] = {"rank": int(label_map.value_of(c, levels)), "n_pixels": n,
                           "amse": amse_from_confusion(cm)["total"],
                           "pred_fraction": [float(v) for v in cm.sum(0) / n]}
    return out


def format_table(result: dict) -> str:
    """A readable text table of one evaluation result."""
    a = result["amse"]

    def f(v):
        return "  -  " if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.3f}"

    t = result.get("rank_threshold", 0.5)
    lines = [f"{result.get('dataset', '')} / {result.get('split', '')}  ({result['n_images']} images, "
             f"label map {result.get('label_map', '')}, haze {result.get('haze', 0)}"
             + (f", ground scale {result['ground_scale']:g}x" if result.get("ground_scale", 1.0) != 1.0 else "")
             + (f", rank threshold {t:g})" if t != 0.5 else ")"),
             f"  mIoU {f(result['miou'])}   Acc {f(result['acc'])}   Dice {f(result['dice'])}   "
             f"MSE {f(result['mse'])}   MAE {f(result.get('mae'))}",
             "  AMSE (alpha 1, beta 3): " + "  ".join(f"{n} {f(a[n])}" for n in (*RANK_NAMES, "total"))]
    if "score_mae" in result:
        lines.append(f"  3-grade score (Ch. 3): MAE {f(result['score_mae'])}   MSE {f(result['score_mse'])}   "
                     f"WMSE {f(result.get('score_wmse'))}")
    ious = result.get("iou_per_rank")
    if ious:
        lines.append("  IoU per rank:          " + "  ".join(f"{n} {f(v)}" for n, v in zip(RANK_NAMES, ious)))
    for name, c in (result.get("per_class") or {}).items():
        shares = "  ".join(f"{r} {100 * v:4.1f}%" for r, v in zip(RANK_ABBREVIATIONS, c["pred_fraction"]))
        lines.append(f"  class {name!r} (rank {c['rank']}, {c['n_pixels']} px): AMSE {f(c['amse'])}   "
                     f"predicted {shares}")
    return "\n".join(lines)


def confusion_image(cm, title: str = "", cell_px: int = 72) -> np.ndarray:
    """Row-normalised confusion matrix as an RGB uint8 picture (rows = ground truth, columns = prediction).

    Each cell shows the fraction of the GT rank's pixels predicted as that rank (darker blue = more).
    """
    import cv2

    cm = np.asarray(cm, dtype=np.float64)
    k = cm.shape[0]
    rows = cm.sum(axis=1, keepdims=True)
    frac = np.divide(cm, rows, out=np.zeros_like(cm), where=rows > 0)
    names = ["VU", "U", "MS", "S", "VS"] if k == 5 else [str(i) for i in range(k)]
    left, top = 70, 60
    h, w = top + k * cell_px + 40, left + k * cell_px + 20
    img = np.full((h, w, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for r in range(k):
        for c in range(k):
            v = frac[r, c]
            colour = (int(255 - 200 * v), int(255 - 140 * v), 255)  # white -> blue (RGB)
            y0, x0 = top + r * cell_px, left + c * cell_px
            cv2.rectangle(img, (x0, y0), (x0 + cell_px - 1, y0 + cell_px - 1), colour, -1)
            cv2.rectangle(img, (x0, y0), (x0 + cell_px - 1, y0 + cell_px - 1), (180, 180, 180), 1)
            txt = f"{v:.2f}" if rows[r, 0] > 0 else "-"
            cv2.putText(img, txt, (x0 + 12, y0 + cell_px // 2 + 6), font, 0.5,
                        (255, 255, 255) if v > 0.6 else (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, names[r], (20, top + r * cell_px + cell_px // 2 + 6), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for c in range(k):
        cv2.putText(img, names[c], (left + c * cell_px + cell_px // 2 - 12, top - 10), font, 0.55, (0, 0, 0), 1,
                    cv2.LINE_AA)
    cv2.putText(img, title[:60], (10, 22), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "rows: ground truth, columns: prediction", (10, h - 14), font, 0.45, (60, 60, 60), 1,
                cv2.LINE_AA)
    return img
