"""COCO evaluation of a detector on ground-truth samples, computed by `pycocotools` (not by hand).

`evaluate_detector` returns `n_images`, `map50`, `map50_95`, per class (by name) `ap50` and `recall50`, and
AP@50 by COCO object size (small < 32^2 px, medium < 96^2, large). Classes absent from the ground truth are
left out of every mean; images without boxes stay in (their detections are false positives).
"""

from __future__ import annotations

import contextlib
import io
import time


from safeland.labels.agents import CLASSES
from safeland.errors import SafelandError, missing_extra

EVAL_CONF = 0.01  # keep low-confidence boxes: AP integrates over the whole precision-recall curve


def coco_ground_truth(samples, classes=CLASSES) -> dict:
    """A COCO ground-truth dict for samples (image ids 1.., category id = class index + 1)."""
    images, annotations = [], []
    for i, s in enumerate(samples, 1):
        w, h = s.width, s.height
        if not (w and h):  # the image's header gives its size (a SafelandError naming it if it is no image)
            from safeland.io import check_images

            (w, h), = check_images([s.image_path])
        images.append({"id": i, "file_name": s.image_path.name, "width": int(w), "height": int(h)})
        for box, c in zip(s.boxes, s.class_ids):
            x1, y1, x2, y2 = (float(v) for v in box)
            annotations.append({"id": len(annotations) + 1, "image_id": i, "category_id": int(c) + 1,
                                "bbox": [x1, y1, x2 - x1, y2 - y1], "area": (x2 - x1) * (y2 - y1), "iscrowd": 0})
    return {"images": images, "annotations": annotations,
            "categories": [{"id": k + 1, "name": n} for k, n in enumerate(classes)]}


def detections_to_coco(detections, image_id: int, file_name: str | None = None) -> list[dict]:
    """COCO results entries (bbox [x, y, w, h]) of one image's `supervision.Detections`."""
    out = []
    names = detections.data.get("class_name") if len(detections) else None
    for k in range(len(detections)):
        x1, y1, x2, y2 = (float(v) for v in detections.xyxy[k])
        entry = {"image_id": int(image_id), "category_id": int(detections.class_id[k]) + 1,
                 "bbox": [round(x1, 2), round(y1, 2), round(x2 - x1, 2), round(y2 - y1, 2)],
                 "score": round(float(detections.confidence[k]), 5)}
        if names is not None:
            entry["category_name"] = str(names[k])
        if file_name is not None:
            entry["file_name"] = file_name
        out.append(entry)
    return out


def coco_scores(gt: dict, results: list[dict], classes=CLASSES) -> dict:
    """pycocotools' bbox evaluation of `results` against `gt`, summarised (see the module docstring)."""
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError:
        raise missing_extra("pycocotools", "detect") from None
    present = sorted({a["category_id"] for a in gt["annotations"]})
    if not present:
        raise SafelandError("the ground truth holds no box of a detector class; nothing to evaluate")
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        coco_gt = COCO()
        coco_gt.dataset = gt
        coco_gt.createIndex()
        coco_dt = coco_gt.loadRes(results) if results else None
        if coco_dt is None:
            return _empty_scores(gt, present, classes)
        ev = COCOeval(coco_gt, coco_dt, "bbox")
        ev.params.catIds = present
        ev.evaluate()
        ev.accumulate()
    prec = ev.eval["precision"]  # (T iou, R recall, K cat, A area, M maxdets)
    rec = ev.eval["recall"]  # (T, K, A, M)

    def mean(a):
        a = a[a > -1]
        return float(a.mean()) if a.size else float("nan")

    per_class = {}
    for k, cat in enumerate(present):
        per_class[classes[cat - 1]] = {"ap50": mean(prec[0, :, k, 0, -1]), "ap50_95": mean(prec[:, :, k, 0, -1]),
                                       "recall50": mean(rec[0, k, 0, -1]),
                                       "n_boxes": sum(1 for a in gt["annotations"] if a["category_id"] == cat)}
    by_size = {name: mean(prec[0, :, :, a, -1]) for a, name in ((1, "small"), (2, "medium"), (3, "large"))}
    return {"n_images": len(gt["images"]), "n_boxes": len(gt["annotations"]), "map50": mean(prec[0, :, :, 0, -1]),
            "map50_95": mean(prec[:, :, :, 0, -1]), "per_class": per_class, "ap50_by_size": by_size}


def _empty_scores(gt, present, classes) -> dict:
    return {"n_images": len(gt["images"]), "n_boxes": len(gt["annotations"]), "map50": 0.0, "map50_95": 0.0,
            "per_class": {classes[c - 1]: {"ap50": 0.0, "ap50_95": 0.0, "recall50": 0.0} for c in present},
            "ap50_by_size": {}}


def evaluate_detector(detector, samples, *, slice_px: int | str | None = None, overlap: float = 0.2,
                      conf: float = EVAL_CONF, max_images: int | None = None, progress: bool = False,
                      gsd_m: float | None = None) -> dict:
    """Run `detector` on every sample's image and score it with pycocotools (see the module docstring).
    `slice_px` and `gsd_m` (the images' ground resolution) as `Detector.detect`.

    Also reports `ms_per_image` (mean wall time of `detector.detect`, decoding and merging included).
    """
    from tqdm import tqdm

    from safeland.io import read_image

    samples = list(samples)[:max_images] if max_images else list(samples)
    if not samples:
        raise SafelandError("no images to evaluate")
    gt = coco_ground_truth(samples, detector.classes)
    results, seconds = [], 0.0
    for i, s in enumerate(tqdm(samples, desc="detect", unit="img", disable=not progress), 1):
        rgb = read_image(s.image_path)
        t0 = time.perf_counter()
        det = detector.detect(rgb, conf=conf, slice_px=slice_px, overlap=overlap, gsd_m=gsd_m)
        seconds += time.perf_counter() - t0
        results.extend(detections_to_coco(det, i))
    scores = coco_scores(gt, results, detector.classes)
    scores["ms_per_image"] = round(1000 * seconds / len(samples), 1)
    return scores
