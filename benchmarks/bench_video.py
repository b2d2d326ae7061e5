"""`safeland.dynamic.video.VideoSafety` on the real AeroScapes sequences: intruded landings, map metrics, stability, speed.

AeroScapes (../shared/data/aeroscapes) has four drone video sequences, 1280x720, with people, bikes and cars
labelled in every frame (mask ids 1, 2, 3). Each sequence is run through `VideoSafety` frame by frame; a
landing is requested at every frame, and the site it gives is judged on the next frames' masks:

- intruded: a person/bike/car pixel of the masks of this frame or the next `--horizon` frames falls inside the
  aircraft's footprint disc (footprint only, margin not counted), the site carried into each of those frames
  through the estimated ego-motion; judged only where at least `--min-future` frames follow;
- availability: share of frames given a site;
- map metrics (thesis Ch. 5): MSE and WMSE (overestimated safety weighs 3x) of the map the site was chosen on,
  against a reference map: the AeroScapes label map's scores of the frame's mask, lowered to 0 wherever an agent
  is during the horizon (masks carried into this frame) and to 0.5..1 within 1 m of it, as the dynamic maps do;
- stability: site switches per minute, and the share of map pixels whose rank changes from one frame to the next
  (the previous map carried through the homography, pixels known in both);
- speed (`--speed`): `VideoSafety.update` per frame on the 1280x720 frames, by stage.

Configurations: static (agents not drawn: the static map alone), current (each agent a disc where it
stands), dynamic (the shipped forecaster's corridors; the default), and dynamic without the temporal smoothing
and the site hysteresis (raw). The detections are the labelled regions' boxes (`--detector gt`, as in
docs/tracking.md) or a detector checkpoint.

    python benchmarks/bench_video.py [--root ../shared/data/aeroscapes] [--fps 5] [--gsd-m 0.03]
    python benchmarks/bench_video.py --speed --detector PATH.pt --backend onnx --sequences 001101
    python benchmarks/bench_video.py --detector safeland/weights/detector.pt --detect-every 2   # detector every 2nd frame
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland import metrics  # noqa: E402
from safeland.dynamic.egomotion import map_points, warp_map  # noqa: E402
from safeland.io import read_image, read_label_image  # noqa: E402
from safeland.labels import get_label_map, to_scores  # noqa: E402
from safeland.types import IGNORE  # noqa: E402
from safeland.dynamic.video import STAGES, VideoSafety, auto_detect_every  # noqa: E402

AGENT_IDS = (1, 2, 3)  # AeroScapes person, bike, car
CONFIGS = {
    "static": dict(forecaster="none"),
    "static raw": dict(forecaster="none", smoothing=0.0, hysteresis=False),
    "current": dict(forecaster="current"),
    "dynamic": dict(),
    "dynamic raw": dict(smoothing=0.0, hysteresis=False),
}
# which sequences the shipped static model (and the detector) trained on: see safeland/weights/MODEL_CARD.md
ROLE = {"040001": "train", "200002": "train", "041007": "val", "001101": "test"}


def sequences(root: Path) -> dict[str, list[tuple[Path, Path]]]:
    out = defaultdict(list)
    for img in sorted((root / "images").glob("*.jpg")):
        seq = img.stem.split("_")[0]
        out[seq].append((img, root / "masks" / f"{img.stem}.png"))
    return dict(out)


def gt_detections(mask: np.ndarray):
    import supervision as sv

    from safeland.dynamic.detect import CLASSES
    from safeland.training.datasets.detection import mask_boxes

    boxes, cids = mask_boxes(mask)
    if not len(boxes):
        return sv.Detections.empty()
    det = sv.Detections(xyxy=np.asarray(boxes, np.float32), confidence=np.ones(len(boxes), np.float32),
                        class_id=np.asarray(cids, int))
    det.data["class_name"] = np.array([CLASSES[c] for c in cids], dtype=object)
    return det


def run_sequence(vs: VideoSafety, frames, detector: str) -> list[dict]:
    """Each frame through `VideoSafety` (frames read beforehand): `update` with the labelled regions as
    detections, or `run` with a detector (the next frame's detection overlapping, as `safeland video` does)."""
    data = [(read_image(i), read_label_image(m)) for i, m in frames]
    if detector == "gt":
        results = (vs.update(rgb, detections=gt_detections(mask)) for rgb, mask in data)
    else:
        results = (res for _, res in vs.run(rgb for rgb, _ in data))
    out = []
    for (_, mask) in data:
        t0, c0 = time.perf_counter(), time.process_time()
        res = next(results)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out.append({"res": res, "mask": mask, "wall_s": wall, "cpu_s": cpu})
    return out


def _grid_H(res, H):
    """A frame-pixel homography in the map grid."""
    s = res.map_scale
    S = np.array([[s, 0, 0.5 * s - 0.5], [0, s, 0.5 * s - 0.5], [0, 0, 1.0]])
    return S @ H @ np.linalg.inv(S)


def judge(run: list[dict], args, label_map) -> dict:
    n = len(run)
    radius_px = args.footprint_m / 2 / args.gsd_m
    falloff_m = 2 * 0.5
    judged = sites = intruded = 0
    mse, wmse = [], []
    for t in range(n):
        res = run[t]["res"]
        future = [j for j in range(t, min(n, t + args.horizon + 1))
                  if run[j]["res"].motion.reference_index == res.motion.reference_index]
        if len(future) - 1 < args.min_future:
            continue
        judged += 1
        to = {j: run[j]["res"].motion.H_ref_to_cur @ np.linalg.inv(res.motion.H_ref_to_cur) for j in future}
        # reference map: label scores, agents' future pixels carried into frame t
        shape = res.map.shape
        mask_small = cv2.resize(run[t]["mask"], (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
        gt, valid = to_scores(mask_small, label_map, return_valid=True)
        occupied = np.zeros(shape, bool)
        for j in future:
            agents = np.isin(cv2.resize(run[j]["mask"], (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST),
                             AGENT_IDS).astype(np.uint8)
            occupied |= warp_map(agents, np.linalg.inv(_grid_H(res, to[j])), shape, nodata=0).astype(bool)
        if occupied.any():
            d = cv2.distanceTransform((~occupied).astype(np.uint8), cv2.DIST_L2, 5) * (args.gsd_m / res.map_scale)
            agent_score = np.where(occupied, 0.0, np.minimum(1.0, 0.5 + 0.5 * d / falloff_m))
            gt = np.minimum(gt, agent_score.astype(np.float32))
        mse.append(metrics.score_mse(res.map.score, gt, valid))
        wmse.append(metrics.wmse(res.map.score, gt, valid))
        if res.site is None:
            continue
        sites += 1
        c = res.to_frame_px(res.site.center_px)
        hit = False
        for j in future:
            cj = map_points(to[j], np.asarray([c]))[0]
            mask = run[j]["mask"]
            disc = np.zeros(mask.shape, np.uint8)
            if np.isfinite(cj).all():
                cv2.circle(disc, (int(round(cj[0])), int(round(cj[1]))), int(round(radius_px)), 1, -1)
            if np.isin(mask[disc.astype(bool)], AGENT_IDS).any():
                hit = True
                break
        intruded += hit
    return {"judged": judged, "sites": sites, "intruded": intruded, "mse": mse, "wmse": wmse}


def stability(run: list[dict], fps: float) -> dict:
    out = defaultdict(float)
    for r in run[1:]:
        if r["res"].switched and r["res"].site_event != "new":
            out["switches"] += 1
            out[f"switch {r['res'].site_event}"] += 1
    out["minutes"] = len(run) / fps / 60
    for a, b in zip(run[:-1], run[1:]):
        ra, rb = a["res"], b["res"]
        if not rb.motion.reliable:
            continue
        H = _grid_H(rb, rb.motion.H_prev_to_cur)
        for key, ma, mb in (("", ra.map, rb.map), ("static ", ra.static_map, rb.static_map)):
            prev = warp_map(ma.ranks, H, mb.shape, nodata=IGNORE)
            both = (prev != IGNORE) & (mb.ranks != IGNORE)
            out[key + "changed"] += int((prev[both] != mb.ranks[both]).sum())
            out[key + "known"] += int(both.sum())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=str(ROOT.parent / "shared" / "data" / "aeroscapes"))
    ap.add_argument("--fps", type=float, default=5.0, help="frame rate assumed (AeroScapes gives none)")
    ap.add_argument("--gsd-m", type=float, default=0.03, help="ground scale, m/px (a guess from the motorbike)")
    ap.add_argument("--footprint-m", type=float, default=1.5)
    ap.add_argument("--margin-m", type=float, default=0.5)
    ap.add_argument("--horizon", type=int, default=24, help="future frames a landing is judged on (24 = 4.8 s)")
    ap.add_argument("--min-future", type=int, default=5, help="judge a frame only with this many frames after it")
    ap.add_argument("--static-every", type=int, default=10)
    ap.add_argument("--model", default="default", help="static safety model")
    ap.add_argument("--detector", default="gt", help="gt (the labelled regions' boxes) or a detector checkpoint")
    ap.add_argument("--backend", default="torch", choices=("torch", "onnx"))
    ap.add_argument("--sequences", default=None, help="comma-separated sequence ids (default all)")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="comma-separated configurations")
    ap.add_argument("--speed", action="store_true", help="time the dynamic configuration only, by stage")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--detect-every", default="auto", metavar="N",
                    help="run the detector on every N-th frame, carrying tracks in between (VideoSafety detect_every; "
                         "default auto, as safeland video: every frame at 5 fps, every 2nd at 25 fps)")
    args = ap.parse_args(argv)
    args.detect_every = args.detect_every if args.detect_every == "auto" else int(args.detect_every)
    root = Path(args.root)
    if not (root / "images").is_dir():
        print(f"bench_video: {root} has no images/ folder; pass --root (AeroScapes, see ../shared/data/README.md)")
        return 2
    seqs = sequences(root)
    if args.sequences:
        seqs = {k: v for k, v in seqs.items() if k in args.sequences.split(",")}
    from safeland.dynamic.detect import Detector
    from safeland.static.predictor import Predictor

    detector = None if args.detector == "gt" else Detector.load(args.detector, backend=args.backend,
                                                                 threads=args.threads)
    predictor = None if args.model == "none" else Predictor.load(args.model, backend=args.backend,
                                                                 threads=args.threads)
    label_map = get_label_map("aeroscapes")
    landing = dict(footprint_m=args.footprint_m, margin_m=args.margin_m, mode="nominal")
    configs = ["dynamic"] if args.speed else args.configs.split(",")
    every = 1 if args.detector == "gt" else auto_detect_every(args.fps) if args.detect_every == "auto" \
        else args.detect_every  # given detections are never skipped
    described = ", ".join(f"{k} ({len(v)} frames, {ROLE.get(k, '?')})" for k, v in seqs.items())
    print(f"AeroScapes {described}; "
          f"{args.fps:g} fps assumed, {args.gsd_m} m/px, footprint {args.footprint_m} m + {args.margin_m} m margin, "
          f"static map every {args.static_every} frames, detections: {args.detector} (detector every {every} "
          f"frame(s), --detect-every {args.detect_every}), backend {args.backend}")
    rows = []
    for name in configs:
        total = defaultdict(float)
        mse, wmse, per_seq, stage_ms, walls = [], [], [], defaultdict(list), []
        for seq, frames in seqs.items():
            vs = VideoSafety(gsd_m=args.gsd_m, fps=args.fps, detector=detector, predictor=predictor,
                             static_every=args.static_every, landing=landing, detect_every=args.detect_every,
                             **CONFIGS[name])
            run = run_sequence(vs, frames, args.detector)
            j, s = judge(run, args, label_map), stability(run, args.fps)
            for k in ("judged", "sites", "intruded"):
                total[k] += j[k]
            for k, v in s.items():
                total[k] += v
            mse += j["mse"]
            wmse += j["wmse"]
            per_seq.append(f"{seq}: {j['intruded']}/{j['sites']} intruded of {j['judged']}")
            for r in run[1:]:  # the first frame pays the loading of the forecaster
                walls.append((r["wall_s"], r["cpu_s"]))
                for k in STAGES:
                    stage_ms[k].append(r["res"].timings_ms.get(k, 0.0))
        rows.append((name, total, mse, wmse, per_seq, stage_ms, walls))
    if not args.speed:
        print("\n| configuration | frames judged | site given | intruded (of sites) | map MSE | map WMSE | "
              "site switches / min (unacceptable + better or best) | pixels changing rank: map (static map) |")
        print("|---|---|---|---|---|---|---|---|")
        for name, t, mse, wmse, per_seq, _, _ in rows:
            avail = t["sites"] / max(t["judged"], 1)
            intr = t["intruded"] / max(t["sites"], 1)
            print(f"| {name} | {int(t['judged'])} | {100 * avail:.1f} % | {100 * intr:.1f} % ({int(t['intruded'])}) | "
                  f"{np.mean(mse):.4f} | {np.mean(wmse):.4f} | {t['switches'] / t['minutes']:.1f} "
                  f"({t['switch unacceptable'] / t['minutes']:.1f} + "
                  f"{(t['switch better'] + t['switch best']) / t['minutes']:.1f}) | "
                  f"{100 * t['changed'] / max(t['known'], 1):.2f} % "
                  f"({100 * t['static changed'] / max(t['static known'], 1):.2f} %) |")
        for name, *_, per_seq, _, _ in rows:
            print(f"  {name}: " + "; ".join(per_seq))
    for name, _, _, _, _, stage_ms, walls in rows:
        wall, cpu = np.array(walls).T
        print(f"\n{name}: {1 / wall.mean():.2f} frames/s wall over {len(wall)} frames (VideoSafety.update; frames "
              f"read beforehand; median {1000 * np.median(wall):.0f} ms); process CPU {1000 * cpu.mean():.0f} ms per "
              f"frame (both cores together); mean wall ms by stage: "
              + ", ".join(f"{k} {np.mean(v):.1f}" for k, v in stage_ms.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
