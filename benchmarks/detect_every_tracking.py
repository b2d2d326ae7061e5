"""What running the detector on every N-th frame costs the tracks (`VideoSafety(detect_every=N)`), on real video.

The shared MOT15 TUD sequences (TUD-Campus, TUD-Stadtmitte: 25 fps, 640x480, a static camera, pedestrians)
have tracking ground truth in every frame and public Faster R-CNN detections (../shared/data/README.md). Each
sequence goes through `VideoSafety` with a stand-in detector that returns the public detections of the frame
it is called on (so only the frames the schedule detects see detections), the static-camera mode (no images
needed), no static model and no site. The tracks of every frame (detected or carried) are scored against the
ground truth with `safeland.dynamic.track.evaluate_mot` (HOTA, MOTA, IDF1), for N = 1, 2, 3, ...

    python benchmarks/detect_every_tracking.py [--every 1,2,3,4] [--data ../shared/data] [--tracker bytetrack]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.dynamic.track import MotData, evaluate_mot, read_mot  # noqa: E402
from safeland.dynamic.video import VideoSafety  # noqa: E402

SEQS = ("TUD-Campus", "TUD-Stadtmitte")
FPS = 25.0  # both TUD sequences (MOTChallenge's MOT15 seqinfo)
FRAME_HW = (480, 640)


class FileDetector:
    """A `safeland.dynamic.detect.Detector` stand-in: the public detections of the frame `VideoSafety` is at."""

    classes = ("person",)

    def __init__(self, dets: MotData, video: list) -> None:
        self.dets, self.video, self.calls = dets, video, 0

    def detect(self, rgb, conf=None, slice_px=None):  # noqa: D102 - the Detector interface
        import supervision as sv

        self.calls += 1
        rows = self.dets.rows(self.video[0].index + 1)  # VideoSafety has already counted this frame
        if not len(rows):
            return sv.Detections.empty()
        out = sv.Detections(xyxy=self.dets.boxes_xyxy[rows].astype(np.float32),
                            confidence=np.clip(self.dets.conf[rows], 0, 1).astype(np.float32),
                            class_id=np.zeros(len(rows), int))
        out.data["class_name"] = np.array(["person"] * len(rows), dtype=object)
        return out


def run(seq_dir: Path, det_path: Path, every: int, tracker: str) -> tuple[dict, int, int]:
    gt = read_mot(seq_dir / "gt" / "gt.txt", kind="gt")
    dets = read_mot(det_path, kind="det")
    n = int(max(gt.frame.max(), dets.frame.max()))
    holder: list = []
    detector = FileDetector(dets, holder)
    vs = VideoSafety(gsd_m=0.05, fps=FPS, detector=detector, predictor=None, forecaster="none", tracker=tracker,
                     choose_site=False, static_camera=True, detect_every=every, overlap=False)
    holder.append(vs)
    frame = np.zeros((*FRAME_HW, 3), np.uint8)
    rows = []
    for k in range(n):
        res = vs.update(frame)
        for i, b in zip(res.tracks.ids, res.tracks.boxes_xyxy):
            rows.append((k + 1, int(i), b[0], b[1], b[2] - b[0], b[3] - b[1]))
    a = np.array(rows, np.float64).reshape(-1, 6)
    res = MotData(frame=a[:, 0].astype(np.int64), ids=a[:, 1].astype(np.int64), boxes_xywh=a[:, 2:6],
                  conf=np.ones(len(a)), classes=np.full(len(a), -1, np.int64), visibility=np.full(len(a), -1.0))
    return evaluate_mot(gt, res, num_frames=n), detector.calls, n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--every", default="1,2,3,4", help="comma-separated N (detector on every N-th frame)")
    ap.add_argument("--tracker", default="bytetrack")
    args = ap.parse_args(argv)
    base = Path(args.data) / "tracking" / "mot15_tud"
    if not base.is_dir():
        print(f"detect_every_tracking: {base} not found; pass --data (see ../shared/data/README.md)")
        return 2
    print(f"MOT15 {', '.join(SEQS)} at {FPS:g} fps, public Faster R-CNN detections, {args.tracker}, through "
          "VideoSafety (static camera)\n")
    print("| sequence | detect every | detector calls | HOTA | MOTA | IDF1 | IDSW | recall | precision |")
    print("|---|---|---|---|---|---|---|---|---|")
    for seq in SEQS:
        for every in (int(v) for v in args.every.split(",")):
            m, calls, n = run(base / seq, base / "sort_frcnn_dets" / seq / "det" / "det.txt", every, args.tracker)
            print(f"| {seq} | {every} | {calls} of {n} | {100 * m['HOTA']:.1f} | {100 * m['MOTA']:.1f} | "
                  f"{100 * m['IDF1']:.1f} | {m['IDSW']} | {100 * m['recall']:.1f} | {100 * m['precision']:.1f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
