"""What `safeland video` writes, as data: one JSON record per frame (schema `safeland/schemas/video-frames-v1.json`),
MOTChallenge rows, the run's summary (`summary.json`: how the input ended, frames promised and read) and the short
report with its plot; `VideoRecorder` writes them all under temporary names in the output folder and renames them
into place together at the end, so that a failed or killed run leaves none of them and an earlier run untouched."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from safeland.dynamic.video.pipeline import STAGES, FrameResult
from safeland.dynamic.video.sources import MAX_FPS, MIN_FPS, VideoSource
from safeland.errors import SafelandError
from safeland.io import SCHEMAS_DIR, TEMP_PREFIX

SCHEMA_NAME = "safeland.video.frame"
SCHEMA_VERSION = 1
SCHEMA_FILE = SCHEMAS_DIR / "video-frames-v1.json"
RUN_SCHEMA_NAME = "safeland.video.run"
# A run's files, renamed into place in this order (summary.json last).
OUTPUTS = ("video.mp4", "frames.jsonl", "tracks.txt", "report.md", "report.png", "summary.json")
MIN_FRAME_PX = 32  # the smallest frame side VideoSafety takes
MAX_FRAME_PX = 8191  # the largest frame side of the MP4 encoder (OpenCV's FFmpeg mpeg4, "mp4v")
# How a run ended (`input_status`): complete; stopped (a live input, by SIGINT: on purpose); truncated (fewer frames
# than the file's container promises); stalled / ended (a live input that stopped sending frames); interrupted.
STATUSES = ("complete", "stopped", "truncated", "stalled", "ended", "interrupted")


def _r(v, nd: int = 2):
    if v is None:
        return None
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0:
        return round(float(a), nd) if np.isfinite(a) else None
    return np.round(a, nd).tolist()


def frame_record(res: FrameResult, source: str = "") -> dict:
    """The JSON-ready record of one frame; all pixels are frame pixels."""
    d = res.detections
    names = d.data.get("class_name") if len(d) else None
    dets = [{"box_xyxy": _r(d.xyxy[k]), "confidence": _r(d.confidence[k], 3) if d.confidence is not None else None,
             "class": str(names[k]) if names is not None else None} for k in range(len(d))]
    tr = res.tracks
    fc = res.forecasts
    cls = {int(i): n for i, n in zip(fc.ids, fc.class_names)}
    tracks = [{"id": int(i), "box_xyxy": _r(b), "class": cls.get(int(i))} for i, b in zip(tr.ids, tr.boxes_xyxy)]
    forecasts = [{"id": int(i), "position_px": _r(p), "mean_px": _r(m, 1), "sigma_px": _r(s, 2)}
                 for i, p, m, s in zip(fc.ids, fc.positions_px, fc.mean_px, fc.sigma_px)]
    site = None
    if res.site is not None:
        s = res.site
        site = {"center_px": _r(res.to_frame_px(s.center_px)), "radius_px": _r(s.radius_px / res.map_scale),
                "center_m": _r(s.center_m), "radius_m": _r(s.radius_m), "min_rank": int(s.min_rank),
                "footprint_score": _r(res.site_score, 4), "selection_score": _r(s.score, 4)}
    m = res.motion
    return {"schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "source": source, "frame": res.index, "t_s": _r(res.t, 4),
            "motion": {"reliable": bool(m.reliable), "reference_index": int(m.reference_index),
                       "H_prev_to_cur": _r(m.H_prev_to_cur, 6)},
            "detections": dets, "tracks": tracks, "forecasts": forecasts,
            "static_refreshed": bool(res.static_refreshed), "detected": bool(res.detected),
            "site": site, "refusal": res.refusal, "switched": bool(res.switched), "site_event": res.site_event,
            "timings_ms": {k: _r(res.timings_ms.get(k, 0.0), 2) for k in STAGES}}


def mot_rows(res: FrameResult) -> list[tuple]:
    """(frame 1-based, id, left, top, width, height, conf) for each track of the frame."""
    tr = res.tracks
    return [(res.index + 1, int(i), float(b[0]), float(b[1]), float(b[2] - b[0]), float(b[3] - b[1]), float(c))
            for i, b, c in zip(tr.ids, tr.boxes_xyxy, tr.scores)]


def summary(records: list[dict], fps: float, wall_s: float) -> dict:
    """Figures of a run from its frame records."""
    n = len(records)
    with_site = sum(r["site"] is not None for r in records)
    switches = sum(bool(r["switched"]) for r in records[1:])  # the first site is not a switch
    minutes = n / fps / 60.0 if fps else float("nan")
    stages = {k: float(np.mean([r["timings_ms"][k] for r in records])) if n else 0.0 for k in STAGES}
    return {"frames": n, "video_s": n / fps if fps else None, "with_site": with_site,
            "availability": with_site / n if n else 0.0, "site_switches": switches,
            "switches_per_min": switches / minutes if minutes else None,
            "fps_end_to_end": n / wall_s if wall_s > 0 else None, "stage_ms": stages,
            "max_agents": max((len(r["tracks"]) for r in records), default=0),
            "detected": sum(bool(r.get("detected", True)) for r in records)}


def check_video_size_and_fps(width: int, height: int, fps: float, what: str = "the frames") -> None:
    """Refuse frames the chain or the MP4 encoder cannot take, and a frame rate outside [MIN_FPS, MAX_FPS],
    before any work (`what` names the frames in the message)."""
    if min(width, height) < MIN_FRAME_PX:
        raise SafelandError(f"{what} are {width}x{height} px; safeland video needs frames of at least "
                            f"{MIN_FRAME_PX}x{MIN_FRAME_PX} px")
    if max(width, height) > MAX_FRAME_PX:
        raise SafelandError(f"{what} are {width}x{height} px, more than the {MAX_FRAME_PX} px a side the MP4 "
                            "encoder (MPEG-4 Part 2) takes; scale the video down first (e.g. ffmpeg -i IN -vf "
                            "scale=3840:-2 OUT)")
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.floating)) or not MIN_FPS <= fps <= MAX_FPS:
        raise SafelandError(f"fps must be a number of frames per second in [{MIN_FPS:g}, {MAX_FPS:g}], got {fps!r}")


def check_writable(folder: str | os.PathLike, what: str = "out_dir") -> None:
    """Refuse a folder in which no file can be made (no permission, a read-only file system; for root too), by
    making and removing a temporary file in it, or in its nearest existing parent while it does not exist yet."""
    import tempfile

    p = Path(folder)
    probe = p
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        return  # a file where a folder should be: safeland.io.check_out_dir names it
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-probe.", dir=probe)
    except OSError as exc:
        where = "" if probe == p else f" (in {probe})"
        raise SafelandError(f"{what} {p}: cannot write in this folder{where} ({exc.strerror or exc}); choose "
                            "another output folder") from None
    os.close(fd)
    os.unlink(tmp)


def existing_outputs(out_dir: str | os.PathLike) -> list[Path]:
    """The entries of `out_dir` with an output's name: files, folders and links (a dangling link too)."""
    return [Path(out_dir) / n for n in OUTPUTS if os.path.lexists(Path(out_dir) / n)]


def input_status(source: VideoSource, frames: int, signal_name: str | None = None,
                 max_frames: int | None = None) -> tuple[str, str]:
    """How a run over `source` ended after `frames` frames (one of STATUSES), and one sentence that says so.

    A signal stops a run: SIGINT stops a live input on purpose ("stopped"); any other signal, or SIGINT on a file
    or folder, interrupts it. Else a file that gave fewer frames than its container promises is truncated, a live
    input that stopped sending frames stalled (its last read waited STALL_S or more) or ended.
    """
    p, name = source.count, source.name
    of = f" of the {p}" if p is not None else ""
    if signal_name is not None:
        if source.live and signal_name == "SIGINT":
            return "stopped", f"stopped by {signal_name} after {frames} frames (a live input runs until it is stopped)"
        return "interrupted", f"interrupted by {signal_name} after {frames}{of} frames"
    if max_frames is not None and frames >= max_frames:
        return "complete", f"{frames}{of} frames read: the limit asked for (max_frames)"
    if p is not None and frames < p:
        return "truncated", (f"{name}: the file is truncated or damaged: {frames} of the {p} frames its container "
                             f"promises could be read")
    if source.live:
        if source.end == "stalled":
            return "stalled", (f"{name}: the {source.kind} stalled: no frame came for {source.waited_s:.0f} s after "
                               f"frame {frames}")
        return "ended", f"{name}: the {source.kind} stopped sending frames after {frames} (it ended or was cut off)"
    return "complete", f"all {frames}{of} frames read"


def run_document(records: list[dict], fps: float, wall_s: float, source: VideoSource, status: str, message: str,
                 exit_status: int, signal_name: str | None = None, max_frames: int | None = None) -> dict:
    """summary.json: how the run ended (status, frames promised and read, the exit status) and its figures."""
    s = summary(records, fps, wall_s)
    return {"schema": RUN_SCHEMA_NAME, "version": 1, "source": source.name, "input_kind": source.kind,
            "status": status, "message": message, "exit_status": int(exit_status), "signal": signal_name,
            "frames_promised": source.count, "frames_read": len(records), "max_frames": max_frames, "fps": fps,
            **{k: v for k, v in s.items() if k != "frames"}}


def _mp4_frame_count(path: Path) -> int:
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if cap.isOpened() else 0
    finally:
        cap.release()


class _Unpublished(Exception):
    """Thrown into the temporary files' context when a recorder is left without `publish`: none is renamed."""


class VideoRecorder:
    """The outputs of one `safeland video` run (`OUTPUTS`), written under temporary names in `out_dir`
    (`safeland.io.atomic_paths`) and renamed into place together by `publish`. Leaving the `with` block without
    publishing (an error) removes them, and a killed run leaves only temporary files (which the next command
    writing into the folder removes): an earlier run's files stay untouched either way. A link with an output's
    name is replaced, never written through.

    `write_frame` (the MP4; one thread) and `add` (the records) may run in two threads, one frame each.
    """

    def __init__(self, out_dir: str | os.PathLike, size: tuple[int, int], fps: float, source: str = ""):
        check_video_size_and_fps(int(size[0]), int(size[1]), fps)
        self.out_dir, self.size, self.fps, self.source = Path(out_dir), (int(size[0]), int(size[1])), float(fps), source
        self.records: list[dict] = []
        self.rows: list[tuple] = []
        self._cm = self._writer = self._jsonl = None

    def __enter__(self) -> "VideoRecorder":
        import cv2

        from safeland.io import atomic_paths

        self._cm = atomic_paths([self.out_dir / n for n in OUTPUTS])
        self._tmp = dict(zip(OUTPUTS, self._cm.__enter__()))
        try:
            self._writer = cv2.VideoWriter(str(self._tmp["video.mp4"]), cv2.VideoWriter_fourcc(*"mp4v"), self.fps,
                                           self.size)
            if not self._writer.isOpened():
                raise SafelandError(f"{self.out_dir / 'video.mp4'}: OpenCV's MP4 encoder (mp4v) does not open here "
                                    f"for {self.size[0]}x{self.size[1]} px at {self.fps:g} fps; install an OpenCV "
                                    "built with FFmpeg (pip install opencv-python)")
            self._jsonl = open(self._tmp["frames.jsonl"], "w", encoding="utf-8")
        except BaseException as exc:
            self.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def write_frame(self, bgr: np.ndarray) -> None:
        """Append an annotated BGR frame of `size` to the MP4."""
        self._writer.write(bgr)

    def add(self, record: dict, rows: list[tuple] = ()) -> None:
        """Append a frame's record (frames.jsonl) and its MOT rows."""
        try:
            self._jsonl.write(json.dumps(record) + "\n")
        except OSError as exc:
            raise SafelandError(f"{self.out_dir / 'frames.jsonl'}: writing it failed ({exc.strerror or exc}); check "
                                "the free space") from None
        self.records.append(record)
        self.rows += list(rows)

    def _close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._jsonl is not None:
            self._jsonl.close()
            self._jsonl = None

    def publish(self, run: dict, wall_s: float) -> None:
        """Close the MP4 and frames.jsonl, check that the MP4 holds every frame, write tracks.txt, the report and
        `run` as summary.json, and rename the six files into place together."""
        from safeland.dynamic.track import write_mot

        self._close()
        n = len(self.records)
        got = _mp4_frame_count(self._tmp["video.mp4"])
        if got != n:
            raise SafelandError(f"{self.out_dir / 'video.mp4'}: the MP4 encoder wrote {got} of the {n} frames; check "
                                f"the free space in {self.out_dir}")
        r = np.array([row[:7] for row in self.rows], np.float64).reshape(-1, 7)
        write_mot(self._tmp["tracks.txt"], r[:, 0], r[:, 1], r[:, 2:6], r[:, 6])
        save_report(self._tmp["report.md"], self._tmp["report.png"], self.records, self.fps, wall_s, self.source,
                    run=run)
        self._tmp["summary.json"].write_text(json.dumps(run, indent=2) + "\n", encoding="utf-8")
        cm, self._cm = self._cm, None
        cm.__exit__(None, None, None)  # the renames

    def __exit__(self, exc_type, exc, tb) -> bool:
        self._close()
        if self._cm is not None:  # not published: the temporary files go, nothing is renamed
            cm, self._cm = self._cm, None
            err = exc if exc is not None else _Unpublished("left without publish")
            cm.__exit__(type(err), err, err.__traceback__)
        return False


def _status_lines(run: dict | None) -> list[str]:
    if not run:
        return []
    promised = run.get("frames_promised")
    lines = [f"- input ({run.get('input_kind')}): {run['frames_read']} frames read"
             + (f" of the {promised} its container promises" if promised is not None else "")]
    if run.get("status") not in (None, "complete"):
        lines.append(f"- **{run['status']}**: {run.get('message', '')} (exit status {run.get('exit_status')})")
    return lines


def write_report(out_dir: Path, records: list[dict], fps: float, wall_s: float, source: str,
                 interrupted: bool = False, run: dict | None = None) -> Path:
    """report.md and report.png in `out_dir`, the pair renamed into place together (`save_report`)."""
    from safeland.io import atomic_paths

    out_dir = Path(out_dir)
    with atomic_paths([out_dir / "report.md", out_dir / "report.png"]) as (md, png):
        save_report(md, png, records, fps, wall_s, source, interrupted=interrupted, run=run)
    return out_dir / "report.md"


def save_report(md_path: Path, png_path: Path, records: list[dict], fps: float, wall_s: float, source: str,
                interrupted: bool = False, run: dict | None = None) -> None:
    """Write report.md and report.png in place (the site's footprint score and the number of tracked agents over
    time; `run`: summary.json, whose status the report states); for paths from `atomic_paths`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    interrupted = interrupted or bool(run and run.get("status") == "interrupted")
    s = summary(records, fps, wall_s)
    t = [r["t_s"] for r in records]
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=100)
    ax.plot(t, [np.nan if r["site"] is None else r["site"]["footprint_score"] for r in records], color="tab:green",
            label="site footprint score")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("score (0..1)")
    ax.set_ylim(0, 1.05)
    ax2 = ax.twinx()
    ax2.step(t, [len(r["tracks"]) for r in records], where="post", color="tab:red", label="tracked agents")
    ax2.set_ylabel("agents")
    ax2.set_ylim(0, max(1, s["max_agents"]) * 1.1)
    ax2.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("site footprint score (grey: no site) and tracked agents", fontsize=9)
    for r in records:
        if r["site"] is None:
            ax.axvspan(r["t_s"], r["t_s"] + 1.0 / fps, color="0.85", lw=0)
    fig.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path, format="png")
    plt.close(fig)
    refusals = [r["refusal"] for r in records if r["refusal"]]
    lines = [f"# safeland video: {source}", "",
             f"- {s['frames']} frames ({s['video_s'] or 0:.1f} s of video at {fps:g} fps)"
             + (" - interrupted before the end" if interrupted else ""),
             *_status_lines(run),
             f"- a site at {s['with_site']} frames ({100 * s['availability']:.1f} %); {s['site_switches']} site "
             f"switch(es)" + (f", {s['switches_per_min']:.1f} per minute" if s["switches_per_min"] is not None else ""),
             f"- at most {s['max_agents']} tracked agents in a frame; the detector ran on {s['detected']} of the frames",
             f"- {s['fps_end_to_end'] or 0:.2f} frames per second end to end (wall clock, with reading and writing)",
             "- mean ms per frame by stage: " + ", ".join(f"{k} {v:.1f}" for k, v in s["stage_ms"].items())]
    if refusals:
        lines.append(f"- last refusal: {refusals[-1]}")
    lines += ["", "![site score and agents over time](report.png)", ""]
    Path(md_path).write_text("\n".join(lines), encoding="utf-8")
