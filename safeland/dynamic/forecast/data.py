"""Trajectory readers (ETH/UCY, Stanford Drone, MOTChallenge) and fixed-length windows.

Every reader returns a `TrackSet`: one row per (frame, agent) with the agent's ground position. Windows
are cut per agent from runs of consecutive sampled frames, so an agent is present in every step of every
window (the protocol behind the published constant-velocity numbers for ETH/UCY and SDD).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError
from safeland.models.seq2seq import neighbour_width

ETH_UCY_SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
# Which recordings belong to each scene (file-name prefixes of the leave-one-out splits). uni_examples and
# crowds_zara03 belong to no test scene: the standard splits keep them in every scene's training portion.
ETH_UCY_SCENE_FILES = {"eth": ("biwi_eth",), "hotel": ("biwi_hotel",), "univ": ("students001", "students003"),
                       "zara1": ("crowds_zara01",), "zara2": ("crowds_zara02",)}
# Held-out split of the shared SDD videos (by video, never by frame): see docs/forecast.md.
SDD_SPLITS = {
    "test": ("deathCircle/video2", "hyang/video14", "quad/video3"),
    "val": ("hyang/video8", "quad/video1"),
    "train": ("deathCircle/video4", "hyang/video7", "hyang/video9", "hyang/video12", "hyang/video13",
              "little/video0", "quad/video0", "quad/video2"),
}
SDD_FPS = 30.0
SDD_SUBSAMPLE = 12  # 30 fps / 12 = 2.5 fps, the ETH/UCY rate
ETH_UCY_FRAME_STEP = 10  # frame ids of the ETH/UCY files step by 10 at 2.5 fps


@dataclass
class TrackSet:
    """Agent positions read from one file.

    Attributes:
        frame: int64 (M,) frame ids (already subsampled: consecutive samples differ by `frame_step`).
        track: int64 (M,) agent ids, unique within the file.
        xy: float64 (M, 2) positions in `unit` (metres for ETH/UCY, pixels for SDD and MOT).
        frame_step: frame-id difference between consecutive samples of one agent.
        unit: "m" or "px".
        m_per_unit: metres per unit (1.0 for metres), or None when unknown.
        source: the file read.
        label: (M,) agent class names where the format has them (SDD), else None.
    """

    frame: np.ndarray
    track: np.ndarray
    xy: np.ndarray
    frame_step: int
    unit: str
    m_per_unit: float | None
    source: str
    label: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @property
    def n_tracks(self) -> int:
        return int(np.unique(self.track).size)


def _check_file(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.is_file():
        raise SafelandError(f"{p}: no such trajectory file; check the path")
    return p


def _empty(p: Path, what: str) -> SafelandError:
    return SafelandError(f"{p}: contains no {what}; pass a non-empty trajectory file")


def _check_rows(p: Path, frame: np.ndarray, track: np.ndarray, lines: np.ndarray) -> None:
    """Frame numbers whole and in 0..MAX_FRAME, agent ids whole, each agent once per frame, or a SafelandError
    naming the first bad line (`lines`: the file line of each row)."""
    from safeland.dynamic.track.mot import MAX_FRAME

    checks = (
        ((frame != np.rint(frame)) | (frame < 0) | (frame > MAX_FRAME),
         f"frame number must be a whole number in 0..{MAX_FRAME}"),
        ((track != np.rint(track)) | (np.abs(track) > MAX_FRAME),
         f"agent id must be a whole number of at most {MAX_FRAME}"),
    )
    for bad, what in checks:
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise SafelandError(f"{p}:{lines[i]}: {what}, got frame {frame[i]:g}, agent {track[i]:g} "
                                f"({int(bad.sum())} such row(s)); fix or delete them")
    key = frame.astype(np.int64) * (2 * MAX_FRAME + 1) + track.astype(np.int64)
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(np.diff(key[order]) == 0)
    if len(dup):
        i = int(order[dup[np.argmin(lines[order[dup + 1]])] + 1])
        raise SafelandError(f"{p}:{lines[i]}: agent {int(track[i])} appears again in frame {int(frame[i])} "
                            f"({len(dup)} duplicate row(s)); each agent may occur once per frame, delete the repeats")


def read_eth_ucy(path: str | os.PathLike) -> TrackSet:
    """Read an ETH/UCY file: `frame ped x y` per line (tab or space separated), metres, 2.5 fps.

    Raises:
        SafelandError: missing or empty file, or a line that is not 4 numbers (names file:line).
    """
    p = _check_file(path)
    rows, lines = [], []
    with open(p, encoding="utf-8", errors="replace") as fh:  # a bad byte fails its line's parse
        for lineno, line in enumerate(fh, 1):
            parts = line.split()
            if not parts:
                continue
            lines.append(lineno)
            try:
                if len(parts) != 4:
                    raise ValueError
                f, t, x, y = (float(v) for v in parts)
            except ValueError:
                raise SafelandError(f"{p}:{lineno}: expected 4 numbers 'frame ped x y', got {line.strip()[:60]!r}; "
                                    "is this an ETH/UCY file?") from None
            rows.append((f, t, x, y))
    if not rows:
        raise _empty(p, "trajectory rows")
    a = np.asarray(rows, dtype=np.float64)
    if not np.isfinite(a).all():
        raise SafelandError(f"{p}: contains NaN or infinite values; clean the file")
    _check_rows(p, a[:, 0], a[:, 1], np.asarray(lines))
    return TrackSet(frame=np.rint(a[:, 0]).astype(np.int64), track=np.rint(a[:, 1]).astype(np.int64),
                    xy=a[:, 2:4].copy(), frame_step=ETH_UCY_FRAME_STEP, unit="m", m_per_unit=1.0, source=str(p))


def read_sdd(path: str | os.PathLike, gsd_m: float | None = None, subsample: int = SDD_SUBSAMPLE,
             labels: tuple[str, ...] | None = None, phase: int = 0) -> TrackSet:
    """Read a Stanford Drone `annotations.txt` as box centres in pixels, subsampled to 2.5 fps.

    Lines are `track_id xmin ymin xmax ymax frame lost occluded generated "label"` at 30 fps. Rows with
    lost=1 (agent outside the view) are dropped; frames whose id is a multiple of `subsample` are kept,
    so one agent's consecutive samples are `subsample` frame ids apart.

    Args:
        path: the annotations file.
        gsd_m: metres per pixel of this video (from `estimated_scales.yaml`), or None when unknown.
        subsample: keep every n-th frame (12 = 2.5 fps).
        labels: keep only these classes (e.g. ("Pedestrian",)); None keeps all.
        phase: keep frames with id % subsample == phase; 0 is the evaluation protocol, other phases give
            more (shifted) training samples of the same video.
    """
    p = _check_file(path)
    if subsample < 1:
        raise SafelandError(f"--frame-step must be a positive number of frames, got {subsample}")
    rows, labs, lines = [], [], []
    n_lines = 0
    with open(p, encoding="utf-8", errors="replace") as fh:  # a bad byte fails its line's parse
        for lineno, line in enumerate(fh, 1):
            if not line.strip():
                continue
            n_lines += 1
            parts = line.split()
            try:
                if len(parts) != 10:
                    raise ValueError
                tid, x0, y0, x1, y1, fr, lost = (int(v) for v in parts[:7])
            except ValueError:
                raise SafelandError(f"{p}:{lineno}: expected 'track_id xmin ymin xmax ymax frame lost occluded "
                                    f"generated \"label\"', got {line.strip()[:60]!r}; is this an SDD "
                                    "annotations file?") from None
            if lost == 1 or fr % subsample != phase:
                continue
            label = parts[9].strip('"')
            if labels is not None and label not in labels:
                continue
            rows.append((fr, tid, 0.5 * (x0 + x1), 0.5 * (y0 + y1)))
            labs.append(label)
            lines.append(lineno)
    if n_lines == 0:
        raise _empty(p, "annotation lines")
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
    _check_rows(p, a[:, 0], a[:, 1], np.asarray(lines, dtype=np.int64))
    return TrackSet(frame=a[:, 0].astype(np.int64), track=a[:, 1].astype(np.int64), xy=a[:, 2:4].copy(),
                    frame_step=subsample, unit="px", m_per_unit=gsd_m, source=str(p),
                    label=np.asarray(labs, dtype=object))


def read_mot_tracks(path: str | os.PathLike, frame_step: int = 1, gsd_m: float | None = None) -> TrackSet:
    """Read a MOTChallenge track/ground-truth file (`frame,id,left,top,width,height,...`) as box centres.

    The file is read by `safeland.dynamic.track.read_mot` (the one MOT reader: frame numbers whole in 1..MAX_FRAME,
    no negative ids, each id once per frame; detections (id = -1) are refused). Frames whose id minus 1 is
    a multiple of `frame_step` are kept (MOT frame ids start at 1). In ground truth files (9 columns) rows
    with conf = 0 ("ignore") are dropped.
    """
    from safeland.dynamic.track.mot import read_mot as read_mot_rows

    p = _check_file(path)
    if frame_step < 1:
        raise SafelandError(f"--frame-step must be a positive number of frames, got {frame_step}")
    mot = read_mot_rows(p, kind="tracks")
    keep = (mot.frame - 1) % frame_step == 0
    if (mot.classes != -1).any():  # MOT16+ ground truth: conf 0 marks ignored boxes
        keep &= mot.conf != 0
    b = mot.boxes_xywh[keep]
    return TrackSet(frame=mot.frame[keep], track=mot.ids[keep], xy=b[:, :2] + 0.5 * b[:, 2:4],
                    frame_step=frame_step, unit="px", m_per_unit=gsd_m, source=str(p))


def read_sdd_scales(path: str | os.PathLike) -> dict[str, float]:
    """Read SDD `estimated_scales.yaml` -> {"scene/videoN": metres per pixel}."""
    import yaml

    p = _check_file(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
        return {f"{scene}/{video}": float(v["scale"]) for scene, vids in data.items() for video, v in vids.items()}
    except (yaml.YAMLError, AttributeError, KeyError, TypeError, ValueError) as exc:
        raise SafelandError(f"{p}: not a scales file of the form scene: videoN: scale: metres per pixel ({exc})") from None


def window_rows(ts: TrackSet, obs: int, pred: int, stride: int = 1) -> np.ndarray:
    """Which samples of `ts` make up each (obs + pred)-step window: int64 (N, obs + pred) row indices.

    An agent's samples are split into runs of consecutive frame ids (difference = `ts.frame_step`); every
    run of length >= obs + pred gives windows starting at each `stride`-th sample. Duplicate (frame, agent)
    rows keep the first. `ts.frame[rows]` and `ts.track[rows]` say when and whose each window is (e.g. to
    replay a recording in time order).
    """
    if obs < 2 or pred < 1:
        raise SafelandError(f"--obs must be >= 2 and --pred >= 1 steps, got obs={obs}, pred={pred}")
    n = obs + pred
    out = []
    order = np.lexsort((ts.frame, ts.track))
    tr, fr = ts.track[order], ts.frame[order]
    bounds = np.flatnonzero(np.diff(tr)) + 1
    for idx in np.split(np.arange(tr.size), bounds):
        if idx.size < n:
            continue
        f = fr[idx]
        keep = np.concatenate([[True], np.diff(f) != 0])
        idx, f = idx[keep], f[keep]
        breaks = np.flatnonzero(np.diff(f) != ts.frame_step) + 1
        for run in np.split(idx, breaks):
            if run.size < n:
                continue
            starts = np.arange(0, run.size - n + 1, stride)
            out.append(order[run[starts[:, None] + np.arange(n)[None, :]]])
    return np.concatenate(out, axis=0) if out else np.zeros((0, n), dtype=np.int64)


def windows(ts: TrackSet, obs: int, pred: int, stride: int = 1, neighbours: int = 0, neighbour_history: int = 1):
    """Cut (obs + pred)-step windows from every agent, present in all steps (`window_rows`).

    Args:
        neighbours: if > 0, also return the states of up to this many other agents at each window's last
            observed frame (`neighbour_states`, with `neighbour_history` past displacements each).

    Returns:
        float64 (N, obs + pred, 2) positions in `ts.unit`; with `neighbours`, the tuple
        (windows, float64 (N, neighbours, 2 + 2 * neighbour_history) neighbour states).
    """
    rows = window_rows(ts, obs, pred, stride)
    wins = ts.xy[rows].astype(np.float64, copy=False)
    if neighbours <= 0:
        return wins
    last = rows[:, obs - 1]
    return wins, neighbour_states(ts, ts.frame[last], ts.track[last], neighbours, history=neighbour_history)


def neighbour_states(ts: TrackSet, frame: np.ndarray, track: np.ndarray, k: int, history: int = 1) -> np.ndarray:
    """The other agents around each (frame, track): position and recent velocities of the k nearest.

    Social context for the forecaster: who else is there when the forecast is made. An agent's velocity is
    its displacement since the previous sample (frame - `ts.frame_step`), zero where it was not seen then;
    with `history` > 1 the displacements of the samples before follow (the neighbour's recent past track).

    Args:
        frame, track: int (N,) the query agents and the frame of their last observation.
        k: neighbours kept per query, nearest first.
        history: displacements per neighbour, newest first (1 = its current velocity only).

    Returns:
        float64 (N, k, 2 + 2 * history) absolute [x, y, vx, vy, vx_-1, vy_-1, ...] in `ts.unit` (velocities
        per sample), NaN rows where fewer than k other agents are present.
    """
    if history < 1:
        raise SafelandError(f"neighbour history must be at least 1 displacement, got {history}")
    out = np.full((len(frame), k, neighbour_width(history)), np.nan)
    if len(frame) == 0 or k <= 0:
        return out
    pos = {(int(f), int(t)): p for f, t, p in zip(ts.frame, ts.track, ts.xy)}
    by_frame: dict[int, list[int]] = {}
    for i, f in enumerate(ts.frame):
        by_frame.setdefault(int(f), []).append(i)
    queries: dict[int, list[int]] = {}
    for q, f in enumerate(frame):
        queries.setdefault(int(f), []).append(q)
    for f, qs in queries.items():
        rows = by_frame.get(f, [])
        if not rows:
            continue
        rows = np.asarray(rows)
        xy, tr = ts.xy[rows], ts.track[rows]
        cols, later = [xy], xy
        for j in range(1, history + 1):  # a sample missing then repeats the later one: zero displacement
            earlier = np.array([pos.get((f - j * ts.frame_step, int(t)), p) for t, p in zip(tr, later)])
            cols.append(later - earlier)
            later = earlier
        state = np.concatenate(cols, axis=1)
        for q in qs:
            me = tr == track[q]
            if not me.any():
                continue
            d = np.linalg.norm(xy - xy[me][0], axis=1)
            d[me] = np.inf
            nearest = np.argsort(d, kind="stable")[:k]
            nearest = nearest[np.isfinite(d[nearest])]
            out[q, :len(nearest)] = state[nearest]
    return out


def _txt_files(folder: Path) -> list[Path]:
    files = sorted(folder.glob("*.txt"))
    if not files:
        raise SafelandError(f"{folder}: no .txt trajectory files; check --root and --scene")
    return files


def eth_ucy_files(root: str | os.PathLike, scene: str, split: str, exclude_scene: str | None = None) -> list[Path]:
    """Files of one leave-one-out split: `<root>/<scene>/<split>/*.txt` (root = the eth_ucy folder).

    exclude_scene: also leave out the recordings of this second scene (leave-two-out splits: models that have
    seen neither scene, so that the other one can stand in for an unseen test scene; see
    benchmarks/scene_memory_nested.py).
    """
    root = Path(root)
    for name, s in (("--scene", scene), ("exclude_scene", exclude_scene)):
        if s is not None and s not in ETH_UCY_SCENES:
            raise SafelandError(f"{name} {s!r}: unknown ETH/UCY scene; choose one of {', '.join(ETH_UCY_SCENES)}")
    if exclude_scene == scene:
        raise SafelandError(f"exclude_scene {exclude_scene!r} is the split's own scene; name another scene")
    folder = root / scene / split
    if not folder.is_dir():
        raise SafelandError(f"{folder}: not found; --root must be the eth_ucy folder holding <scene>/{split}/")
    drop = ETH_UCY_SCENE_FILES[exclude_scene] if exclude_scene else ()
    return [f for f in _txt_files(folder) if not f.name.startswith(drop)]


def sdd_video_dirs(root: str | os.PathLike, videos: str | tuple[str, ...] | list[str] | None) -> list[str]:
    """Resolve an SDD selection: a split name ("train", "val", "test"), "all", a scene name, or video list."""
    root = Path(root)
    if not root.is_dir():
        raise SafelandError(f"--root {root}: not a folder; pass the sdd folder holding <scene>/videoN/")
    available = sorted(str(p.parent.relative_to(root)) for p in root.glob("*/video*/annotations.txt"))
    if not available:
        raise SafelandError(f"--root {root}: no <scene>/videoN/annotations.txt found; pass the sdd folder")
    if videos is None or videos == "all":
        return available
    if isinstance(videos, str):
        if videos in SDD_SPLITS:
            sel = list(SDD_SPLITS[videos])
        else:
            sel = [v for v in available if v == videos or v.split("/")[0] == videos]
            if not sel:
                raise SafelandError(f"--scene {videos!r}: no such SDD split, scene or video under {root}; "
                                    f"use train/val/test/all, a scene, or scene/videoN")
    else:
        sel = list(videos)
    missing = [v for v in sel if v not in available]
    if missing:
        raise SafelandError(f"SDD videos {missing} have no annotations.txt under {root}")
    return sel


def load_windows(dataset: str, root: str | os.PathLike, obs: int, pred: int, scene: str | None = None,
                 split: str = "test", frame_step: int | None = None, stride: int = 1,
                 gsd_m: float | None = None, labels: tuple[str, ...] | None = None, neighbours: int = 0,
                 neighbour_history: int = 1, phases: int = 1) -> dict:
    """Windows of a dataset selection, plus units.

    Args:
        dataset: "eth_ucy" (root = the eth_ucy folder; scene required; split train/val/test),
            "sdd" (root = the sdd folder; scene = split name, scene or scene/videoN; default the test split),
            "mot" (root = a MOT track/gt file, or a sequence folder holding gt/gt.txt).
        frame_step: SDD/MOT subsampling in frames (default 12 for SDD, 1 for MOT); ignored for ETH/UCY.
        gsd_m: metres per pixel for MOT (SDD reads estimated_scales.yaml).
        neighbours: if > 0, also the states of up to this many other agents at each window's last observed
            frame ("neighbours", see `neighbour_states`; for the social seq2seq model), each with
            `neighbour_history` past displacements.
        phases: SDD only: read each video at this many 2.5 fps sampling phases (frame id % 12 = 0, 1, ...),
            each phase a recording of its own (more windows of the same tracks, e.g. for a class with few
            validation tracks; 1 = the evaluation protocol).

    Returns:
        {"windows": float64 (N, obs+pred, 2) in data units, "m_per_unit": float (N,) metres per unit per
         window (NaN where unknown), "unit": "m"|"px", "sources": [files], "recording": int (N,) index of each
         window's file in "sources", "last_frame": int (N,) frame id of its last observed sample,
         "frame_steps": [frame-id step of each source]}, "labels" (N,) each window's class (SDD) where
        the format has classes, and "neighbours" float64
        (N, neighbours, 2 + 2 * neighbour_history) in data units when asked for.
    """
    wins, scales, sources, nbrs, labs = [], [], [], [], []
    if dataset == "eth_ucy":
        if scene is None:
            raise SafelandError("--scene is required for --dataset eth_ucy (eth, hotel, univ, zara1, zara2)")
        files = eth_ucy_files(root, scene, split)
        unit = "m"
        tsets = [read_eth_ucy(f) for f in files]
    elif dataset == "sdd":
        root = Path(root)
        vids = sdd_video_dirs(root, scene if scene is not None else "test")
        scale_file = root / "estimated_scales.yaml"
        table = read_sdd_scales(scale_file) if scale_file.is_file() else {}
        unit = "px"
        sub = frame_step or SDD_SUBSAMPLE
        if not 1 <= int(phases) <= sub:
            raise SafelandError(f"phases must be 1..{sub} (the sampling phases of a {sub}-frame step), got {phases}")
        tsets = [read_sdd(root / v / "annotations.txt", gsd_m=table.get(v), subsample=sub, labels=labels,
                          phase=ph) for v in vids for ph in range(int(phases))]
    elif dataset == "mot":
        p = Path(root)
        if p.is_dir():
            p = p / "gt" / "gt.txt"
        unit = "px"
        tsets = [read_mot_tracks(p, frame_step=frame_step or 1, gsd_m=gsd_m)]
    else:
        raise SafelandError(f"--dataset {dataset!r}: unknown; choose eth_ucy, sdd or mot")
    recording, last_frames = [], []
    for i, ts in enumerate(tsets):
        rows = window_rows(ts, obs, pred, stride)
        last = rows[:, obs - 1]
        if neighbours > 0:
            nbrs.append(neighbour_states(ts, ts.frame[last], ts.track[last], neighbours, history=neighbour_history))
        wins.append(ts.xy[rows].astype(np.float64, copy=False))
        scales.append(np.full(len(rows), np.nan if ts.m_per_unit is None else ts.m_per_unit))
        sources.append(ts.source)
        recording.append(np.full(len(rows), i, dtype=np.int64))
        last_frames.append(ts.frame[last])
        labs.append(None if ts.label is None else ts.label[last])
    w = np.concatenate(wins) if wins else np.zeros((0, obs + pred, 2))
    out = {"windows": w, "m_per_unit": np.concatenate(scales), "unit": unit, "sources": sources,
           "recording": np.concatenate(recording) if recording else np.zeros(0, np.int64),
           "last_frame": np.concatenate(last_frames).astype(np.int64) if last_frames else np.zeros(0, np.int64),
           "frame_steps": [int(ts.frame_step) for ts in tsets]}
    if labs and all(lab is not None for lab in labs):
        out["labels"] = np.concatenate(labs)
    if neighbours > 0:
        out["neighbours"] = np.concatenate(nbrs) if nbrs else np.zeros((0, neighbours, neighbour_width(neighbour_history)))
    return out
