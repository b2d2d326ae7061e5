"""MOTChallenge files: `MotData`, `read_mot` (the one reader, also behind `safeland.dynamic.forecast.data.read_mot_tracks`)
and `write_mot`.

Lines are `frame,id,left,top,width,height,conf,x,y,z` (MOT15 and results) or
`frame,id,left,top,width,height,flag,class,visibility` (MOT16+ ground truth). Frame numbers are whole numbers
from 1 to `MAX_FRAME`; nothing downstream allocates per frame number, so a sparse file costs what its rows
cost (issue 19: one row at frame 100000000 used to hang `safeland track`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError
from safeland.io import atomic_path

__all__ = ["MAX_FRAME", "MotData", "read_mot", "write_mot", "empty_mot"]

# A frame number above this is more than a year of 30 fps video: a typo or a corrupt file, refused.
MAX_FRAME = 10**9
# A box corner farther than this from the image's origin is no box in pixels: refused, as it would overflow
# (left + width = inf) or become infinite as float32 in the trackers.
MAX_BOX_PX = 1e7
_MAX_SCORE = float(np.finfo(np.float32).max)
KINDS = ("det", "gt", "res", "tracks")  # "tracks": a tracker result or a ground truth, whichever it is
_WHAT = {"det": "detection", "gt": "gt", "res": "result", "tracks": "track"}


@dataclass
class MotData:
    """Rows of a MOTChallenge file (det.txt, gt.txt or a tracker result), one entry per box.

    Attributes:
        frame: int64 (N,) 1-based frame numbers.
        ids: int64 (N,) track ids (-1 for detections).
        boxes_xywh: float64 (N, 4) left, top, width, height in pixels.
        conf: float64 (N,) detection score, or the gt 'consider' flag (0 = ignore).
        classes: int64 (N,) class ids (MOT16+ gt: 1 = pedestrian; -1 where the file has none).
        visibility: float64 (N,) gt visibility ratio (-1 where unknown).
        path: file it was read from ("" when built in memory).
    """

    frame: np.ndarray
    ids: np.ndarray
    boxes_xywh: np.ndarray
    conf: np.ndarray
    classes: np.ndarray
    visibility: np.ndarray
    path: str = ""
    _index: dict[int, np.ndarray] | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @property
    def boxes_xyxy(self) -> np.ndarray:
        """float64 (N, 4) x1, y1, x2, y2."""
        b = self.boxes_xywh
        return np.concatenate([b[:, :2], b[:, :2] + b[:, 2:4]], axis=1)

    def frames(self) -> np.ndarray:
        """Sorted unique frame numbers present."""
        return np.unique(self.frame)

    def rows(self, frame: int) -> np.ndarray:
        """int64 indices of the rows of one frame (empty if none)."""
        if self._index is None:
            order = np.argsort(self.frame, kind="stable")
            f = self.frame[order]
            uniq, start = np.unique(f, return_index=True)
            ends = list(start[1:]) + [len(f)]
            self._index = {int(u): order[s:e] for u, s, e in zip(uniq, start, ends)}
        return self._index.get(int(frame), np.zeros(0, dtype=np.int64))

    def subset(self, mask: np.ndarray) -> "MotData":
        """Rows where `mask` (bool (N,)) is true."""
        return MotData(self.frame[mask], self.ids[mask], self.boxes_xywh[mask], self.conf[mask],
                       self.classes[mask], self.visibility[mask], self.path)


def empty_mot(path: str = "") -> MotData:
    """A `MotData` with no rows."""
    z = np.zeros(0, dtype=np.int64)
    return MotData(z, z.copy(), np.zeros((0, 4)), np.zeros(0), z.copy(), np.zeros(0), path)


def _parse_line(p: Path, lineno: int, s: str) -> tuple[list[float], int]:
    """One data line -> (10 floats (missing columns: conf 1, the rest -1), the number of values on the line),
    or a SafelandError naming file:line."""
    parts = [t for t in (s.split(",") if "," in s else s.split()) if t.strip() != ""]
    if len(parts) < 6:
        raise SafelandError(f"{p}:{lineno}: expected at least 6 comma-separated values "
                            f"(frame,id,left,top,width,height,...), got {len(parts)}")
    try:
        vals = [float(t) for t in parts[:10]]
    except ValueError:
        raise SafelandError(f"{p}:{lineno}: non-numeric value in {s[:80]!r}; fix or delete this line") from None
    if not all(math.isfinite(v) for v in vals):
        raise SafelandError(f"{p}:{lineno}: NaN or infinite value; fix or delete this line")
    if vals[0] < 1 or vals[0] != int(vals[0]):
        raise SafelandError(f"{p}:{lineno}: frame number must be a whole number >= 1, got {parts[0]}")
    if vals[0] > MAX_FRAME:
        raise SafelandError(f"{p}:{lineno}: frame number {parts[0]} is above {MAX_FRAME} (over a year of 30 fps "
                            "video); fix or delete this line")
    if vals[1] != int(vals[1]) or abs(vals[1]) > MAX_FRAME:
        raise SafelandError(f"{p}:{lineno}: id must be a whole number of at most {MAX_FRAME}, got {parts[1]}")
    if vals[4] < 0 or vals[5] < 0:
        raise SafelandError(f"{p}:{lineno}: negative box width or height ({parts[4]}, {parts[5]})")
    n = len(parts)
    vals += [-1.0] * (10 - len(vals))
    if n < 7:
        vals[6] = 1.0
    return vals, n


def _check_ids(p: Path, kind: str, a: np.ndarray, linenos: np.ndarray) -> None:
    """Track files: no negative id (unless every id is -1: a detection file) and each id once per frame."""
    if np.all(a[:, 1] == -1):  # MOTChallenge detections carry id -1
        instead = {"gt": "the ground truth (gt/gt.txt)", "res": "the tracker output"}.get(kind,
                                                                                      "tracks or ground truth")
        raise SafelandError(f"{p}: every id is -1, so this is a detection file, not a {_WHAT[kind]} file with "
                            f"tracks; pass {instead} instead")
    neg = np.flatnonzero(a[:, 1] < 0)
    if len(neg):
        raise SafelandError(f"{p}:{linenos[neg[0]]}: track id {int(a[neg[0], 1])} is negative ({len(neg)} such "
                            "row(s)); track ids must be >= 0, fix or delete these rows")
    key = a[:, 0].astype(np.int64) * (2 * MAX_FRAME + 1) + a[:, 1].astype(np.int64)
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(np.diff(key[order]) == 0)
    if len(dup):
        second = order[dup + 1]
        first = second[np.argmin(linenos[second])]
        raise SafelandError(f"{p}:{linenos[first]}: id {int(a[first, 1])} appears again in frame {int(a[first, 0])} "
                            f"({len(dup)} duplicate row(s)); each id may occur once per frame, delete the repeats")


def _check_boxes(p: Path, a: np.ndarray, linenos: np.ndarray) -> None:
    """Box corners within `MAX_BOX_PX` of the origin and scores finite as float32 (vectorised over the rows)."""
    with np.errstate(over="ignore", invalid="ignore"):
        corners = np.concatenate([a[:, 2:4], a[:, 2:4] + a[:, 4:6]], axis=1)
    far = np.flatnonzero(~(np.abs(corners) <= MAX_BOX_PX).all(axis=1))
    if len(far):
        raise SafelandError(f"{p}:{linenos[far[0]]}: a box corner lies beyond {MAX_BOX_PX:g} px, no box in pixels "
                            f"({len(far)} such row(s)); fix or delete this line")
    big = np.flatnonzero(~(np.abs(a[:, 6]) <= _MAX_SCORE))
    if len(big):
        raise SafelandError(f"{p}:{linenos[big[0]]}: the score {a[big[0], 6]:g} is too large to be one "
                            f"({len(big)} such row(s)); fix or delete this line")


def read_mot(path: str | os.PathLike, kind: str = "res", gt_format: str = "auto") -> MotData:
    """Read a MOTChallenge text file.

    Lines are `frame,id,left,top,width,height[,conf[,x|class[,y|visibility[,z]]]]` (comma, or
    whitespace, separated). Blank lines and lines starting with '#' are skipped.

    Args:
        path: the file.
        kind: "det", "gt", "res" or "tracks" (a result or a ground truth). Used in messages and for the
            column meaning (see `gt_format`); every kind but "det" is checked as a track file: no negative
            id and each id at most once per frame.
        gt_format: for gt and tracks files, "mot16" (columns 8, 9 = class, visibility: MOT16/17/20), "mot15"
            (columns 8-10 = world x, y, z, no classes) or "auto": MOT16+ when every line has exactly 9
            values, MOT15 otherwise (MOT15 gt lines have 10). Det/res files never carry classes.

    Returns:
        `MotData`.

    Raises:
        SafelandError: missing file, no data lines, or a malformed line (named as file:line): not numbers,
            NaN or infinite values, a box corner beyond `MAX_BOX_PX` or a score beyond float32, a frame number that is not a whole number in 1..`MAX_FRAME`, a fractional id, a negative box
            size; in track files a negative id or an id twice in one frame.
    """
    p = Path(path)
    if kind not in KINDS:
        raise SafelandError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if not p.is_file():
        raise SafelandError(f"{p}: no such {_WHAT[kind]} file; check the path")
    if gt_format not in ("auto", "mot15", "mot16"):
        raise SafelandError(f"gt_format must be 'auto', 'mot15' or 'mot16', got {gt_format!r}")
    rows: list[list[float]] = []
    linenos: list[int] = []
    ncols: set[int] = set()
    with open(p, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, start=1):
            s = line.strip()
            if s and not s.startswith("#"):
                vals, n = _parse_line(p, lineno, s)
                rows.append(vals)
                linenos.append(lineno)
                ncols.add(n)
    if not rows:
        raise SafelandError(f"{p}: contains no data lines; is it the right {_WHAT[kind]} file?")
    a = np.asarray(rows, dtype=np.float64)
    _check_boxes(p, a, np.asarray(linenos))
    if kind != "det":
        _check_ids(p, kind, a, np.asarray(linenos))
    with_classes = kind in ("gt", "tracks") and (gt_format == "mot16" or (gt_format == "auto" and ncols == {9}))
    return MotData(
        frame=a[:, 0].astype(np.int64),
        ids=a[:, 1].astype(np.int64),
        boxes_xywh=a[:, 2:6].copy(),
        conf=a[:, 6].copy(),
        classes=a[:, 7].astype(np.int64) if with_classes else np.full(len(a), -1, dtype=np.int64),
        visibility=a[:, 8].copy() if with_classes else np.full(len(a), -1.0),
        path=str(p),
    )


def write_mot(path: str | os.PathLike, frame: np.ndarray, ids: np.ndarray, boxes_xywh: np.ndarray,
              conf: np.ndarray | None = None) -> Path:
    """Write a MOTChallenge result file atomically (`frame,id,left,top,width,height,conf,-1,-1,-1`).

    Args:
        path: destination.
        frame: int (N,) 1-based frames.
        ids: int (N,) track ids.
        boxes_xywh: float (N, 4) left, top, width, height in pixels.
        conf: float (N,) scores, or None (written as 1).

    Returns:
        The path written.
    """
    frame = np.asarray(frame, dtype=np.int64).reshape(-1)
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    boxes = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    conf = np.ones(len(frame)) if conf is None else np.asarray(conf, dtype=np.float64).reshape(-1)
    if not (len(frame) == len(ids) == len(boxes) == len(conf)):
        raise SafelandError("write_mot: frame, ids, boxes and conf must have the same length")
    order = np.lexsort((ids, frame))
    lines = [
        f"{frame[i]},{ids[i]},{boxes[i, 0]:.3f},{boxes[i, 1]:.3f},{boxes[i, 2]:.3f},{boxes[i, 3]:.3f},"
        f"{conf[i]:.5g},-1,-1,-1\n"
        for i in order
    ]
    with atomic_path(path) as tmp:
        tmp.write_text("".join(lines), encoding="utf-8")
    return Path(path)
