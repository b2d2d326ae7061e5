"""Tracking evaluation: HOTA, CLEAR (MOTA...) and Identity (IDF1...) metrics.

Computed with the `trackers.eval` functions (a re-implementation of TrackEval's metric code) on data prepared
the way TrackEval's MOTChallenge loader prepares it (`prepare`). Work scales with the rows of the two files:
only frames that hold a box are timesteps.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from safeland.errors import SafelandError
from safeland.dynamic.track.mot import MotData, empty_mot, read_mot
from safeland.dynamic.track.trackers_adapter import box_iou

__all__ = ["evaluate_mot", "evaluate_mot_files", "prepare"]

_PEDESTRIAN = 1
_DISTRACTORS = (2, 7, 8, 12)  # person_on_vehicle, static_person, distractor, reflection (MOT16/17/20)



def prepare(gt: MotData, res: MotData, num_frames: int | None) -> dict[str, Any]:
    """Per-frame ids and IoU matrices, as TrackEval's MotChallenge2DBox builds them.

    MOT15-style gt (no class column, i.e. every class -1) keeps every row whose flag is not 0; MOT16+ gt
    keeps pedestrians (class 1) with flag != 0 and removes tracker boxes matched (Hungarian, IoU >= 0.5)
    to distractor-class rows before scoring.
    """
    from scipy.optimize import linear_sum_assignment

    mot15 = bool((gt.classes == -1).all())
    frames_all = np.concatenate([gt.frame, res.frame]) if len(res) else gt.frame
    n_frames = int(num_frames) if num_frames is not None else int(frames_all.max()) if len(frames_all) else 0
    # Only frames with a row are timesteps: a frame without gt and without result boxes changes no metric
    # (trackers.eval and TrackEval skip it), and walking 1..n_frames would cost the largest frame number.
    timesteps = np.unique(frames_all[(frames_all >= 1) & (frames_all <= n_frames)])
    gt_valid = (gt.conf != 0) if mot15 else ((gt.conf != 0) & (gt.classes == _PEDESTRIAN))
    gt_ids_sorted = np.unique(gt.ids[gt_valid])
    res_ids_sorted = np.unique(res.ids[res.ids >= 0]) if len(res) else np.zeros(0, dtype=np.int64)
    gmap = {int(v): i for i, v in enumerate(gt_ids_sorted)}
    tmap = {int(v): i for i, v in enumerate(res_ids_sorted)}
    out_g, out_t, out_s = [], [], []
    n_gt = n_tr = 0
    for f in timesteps.tolist():
        gr = gt.rows(f)
        tr = res.rows(f) if len(res) else np.zeros(0, dtype=np.int64)
        tr = tr[res.ids[tr] >= 0]
        t_ids = res.ids[tr]
        if len(np.unique(t_ids)) != len(t_ids):
            dup = t_ids[np.argmax([np.sum(t_ids == v) for v in t_ids])]
            raise SafelandError(f"{res.path or 'result'}: track id {dup} appears twice in frame {f}; "
                                "each id may occur once per frame")
        t_boxes = res.boxes_xywh[tr]
        if not mot15 and len(tr) and len(gr):
            dmask = np.isin(gt.classes[gr], _DISTRACTORS)
            if dmask.any():
                iou = box_iou(gt.boxes_xywh[gr], t_boxes, "xywh")
                iou[iou < 0.5 - np.finfo(float).eps] = 0
                mr, mc = linear_sum_assignment(-iou)
                ok = iou[mr, mc] > np.finfo(float).eps
                mr, mc = mr[ok], mc[ok]
                drop = mc[dmask[mr]]
                keep = np.ones(len(tr), dtype=bool)
                keep[drop] = False
                t_ids, t_boxes = t_ids[keep], t_boxes[keep]
        gv = gr[gt_valid[gr]]
        g_ids = np.array([gmap[int(v)] for v in gt.ids[gv]], dtype=np.intp)
        t_rm = np.array([tmap[int(v)] for v in t_ids], dtype=np.intp)
        out_g.append(g_ids)
        out_t.append(t_rm)
        out_s.append(box_iou(gt.boxes_xywh[gv], t_boxes, "xywh"))
        n_gt += len(g_ids)
        n_tr += len(t_rm)
    return {"gt_ids": out_g, "tracker_ids": out_t, "similarity_scores": out_s, "num_frames": n_frames,
            "num_gt_ids": len(gmap), "num_tracker_ids": len(tmap), "num_gt_dets": n_gt,
            "num_tracker_dets": n_tr, "num_timesteps": len(out_g), "mot15": mot15}


def evaluate_mot(gt: MotData, res: MotData, iou_threshold: float = 0.5, num_frames: int | None = None) -> dict:
    """Score a tracking result against ground truth.

    Args:
        gt: ground truth (`read_mot(..., kind="gt")`).
        res: tracker output (`read_mot(..., kind="res")`); may be empty.
        iou_threshold: IoU needed for a match in CLEAR (MOTA) and Identity (IDF1) metrics; HOTA always
            averages over alpha = 0.05, 0.10, ..., 0.95.
        num_frames: sequence length (default: last frame in either file).

    Returns:
        dict of floats in [0, 1] (HOTA, DetA, AssA, DetRe, DetPr, AssRe, AssPr, LocA, MOTA (can be < 0),
        MOTP, IDF1, IDR, IDP, recall, precision) and counts (TP, FP, FN, IDSW, MT, PT, ML, Frag, IDTP,
        IDFP, IDFN, num_frames, num_gt_dets, num_gt_ids, num_tracker_dets, num_tracker_ids).
    """
    from trackers.eval import compute_clear_metrics, compute_hota_metrics, compute_identity_metrics

    if not (0.0 < iou_threshold <= 1.0):
        raise SafelandError(f"iou_threshold must be in (0, 1], got {iou_threshold}")
    d = prepare(gt, res, num_frames)
    args = (d["gt_ids"], d["tracker_ids"], d["similarity_scores"])
    clear = compute_clear_metrics(*args, threshold=iou_threshold)
    ident = compute_identity_metrics(*args, threshold=iou_threshold)
    hota = compute_hota_metrics(*args)

    def f(x: Any) -> float:
        return float(np.mean(x)) if np.ndim(x) else float(x)

    return {
        "HOTA": f(hota["HOTA"]), "DetA": f(hota["DetA"]), "AssA": f(hota["AssA"]),
        "DetRe": f(hota["DetRe"]), "DetPr": f(hota["DetPr"]), "AssRe": f(hota["AssRe"]),
        "AssPr": f(hota["AssPr"]), "LocA": f(hota["LocA"]),
        "MOTA": float(clear["MOTA"]), "MOTP": float(clear["MOTP"]),
        "IDF1": float(ident["IDF1"]), "IDR": float(ident["IDR"]), "IDP": float(ident["IDP"]),
        "recall": float(clear["CLR_Re"]), "precision": float(clear["CLR_Pr"]),
        "TP": int(clear["CLR_TP"]), "FP": int(clear["CLR_FP"]), "FN": int(clear["CLR_FN"]),
        "IDSW": int(clear["IDSW"]), "MT": int(clear["MT"]), "PT": int(clear["PT"]), "ML": int(clear["ML"]),
        "Frag": int(clear["Frag"]), "IDTP": int(ident["IDTP"]), "IDFP": int(ident["IDFP"]),
        "IDFN": int(ident["IDFN"]), "num_frames": d["num_frames"], "num_gt_dets": d["num_gt_dets"],
        "num_gt_ids": d["num_gt_ids"], "num_tracker_dets": d["num_tracker_dets"],
        "num_tracker_ids": d["num_tracker_ids"], "iou_threshold": float(iou_threshold),
        "gt_format": "MOT15 (no classes)" if d["mot15"] else "MOT16+ (pedestrian class, distractors removed)",
    }


def evaluate_mot_files(gt_path: str | os.PathLike, res_path: str | os.PathLike, iou_threshold: float = 0.5,
                       num_frames: int | None = None, gt_format: str = "auto") -> dict:
    """`evaluate_mot` on two files. A result file without data lines scores as 'no tracks'.

    Args:
        gt_path: gt.txt (see `read_mot` for `gt_format`).
        res_path: tracker output.
        iou_threshold, num_frames: see `evaluate_mot`.
        gt_format: "auto", "mot15" or "mot16".
    """
    gt = read_mot(gt_path, kind="gt", gt_format=gt_format)
    rp = Path(res_path)
    if rp.is_file() and not any(
        ln.strip() and not ln.lstrip().startswith("#")
        for ln in rp.read_text(encoding="utf-8", errors="replace").splitlines()
    ):
        res = empty_mot(str(rp))
    else:
        res = read_mot(rp, kind="res")
    return evaluate_mot(gt, res, iou_threshold=iou_threshold, num_frames=num_frames)
