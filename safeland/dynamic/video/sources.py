"""Frames for `safeland video`: a video file (mp4/mov/avi... through OpenCV's FFmpeg), a folder of frames, or a
live camera index / stream URL.

A `VideoSource` also says how its frames ended (`end`): a file gives the frames its container promises (`count`),
or fewer when it is truncated or a frame cannot be decoded; a live input runs until it is stopped, or until it
stops sending frames (ended, or stalled: a read that waited `STALL_S` or more before it failed)."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from safeland.errors import SafelandError

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".ts")
LIVE_KINDS = ("camera", "stream")
# The frame rates taken (those of VideoSafety): a frame every 10 s .. high-speed cameras. A file whose header
# gives a rate outside them has an unknown rate (pass fps).
MIN_FPS, MAX_FPS = 0.1, 1000.0
# A live input's failed read that waited this long was a stall (OpenCV's FFmpeg gives up a read after 30 s);
# a quicker failure is the end of the stream.
STALL_S = 5.0


@dataclass
class VideoSource:
    """An opened input: `frames()` yields uint8 RGB frames in order; `fps` is the frame rate (None = unknown).

    While and after the frames are read: `read` counts the frames yielded, and `end` says how they ended (None
    while reading; "end": the input gave no more frames; "stalled": a live input's read waited `waited_s` before
    it failed).
    """

    name: str
    kind: str  # "file", "folder", "camera", "stream"
    fps: float | None
    size: tuple[int, int]  # (width, height) of the first frame
    count: int | None  # frames, where known (the container's frame count, the folder's images)
    _frames: Iterator[np.ndarray] = field(default_factory=lambda: iter(()), repr=False)
    read: int = 0
    end: str | None = None
    waited_s: float = 0.0

    @property
    def live(self) -> bool:
        """A camera or a stream: it runs until it is stopped."""
        return self.kind in LIVE_KINDS

    def frames(self) -> Iterator[np.ndarray]:
        return self._frames


def _capture_frames(cap, first: np.ndarray, source: VideoSource) -> Iterator[np.ndarray]:
    import cv2

    try:
        source.read = 1
        yield first
        while True:
            t0 = time.monotonic()
            ok, bgr = cap.read()
            if not ok or bgr is None:
                source.waited_s = time.monotonic() - t0
                source.end = "stalled" if source.live and source.waited_s >= STALL_S else "end"
                return
            source.read += 1
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def _folder_frames(paths: list[Path], source: VideoSource) -> Iterator[np.ndarray]:
    from safeland.io import read_image

    for p in paths:
        frame = read_image(p)
        source.read += 1
        yield frame
    source.end = "end"


def _check_folder(folder: str, paths: list[Path]) -> tuple[int, int]:
    """Every frame of a folder is an image (its header; a corrupt body is found as it is read) of the first
    frame's size: one line naming the first that is not, before any work. Returns the size."""
    from safeland.io import check_images

    sizes = check_images(paths)
    for p, size in zip(paths, sizes):
        if tuple(size) != tuple(sizes[0]):
            raise SafelandError(f"INPUT {folder}: frame {p.name} is {size[0]}x{size[1]} px but the frames before it "
                                f"are {sizes[0][0]}x{sizes[0][1]}; a video has one frame size (resize or remove it)")
    return tuple(sizes[0])


def open_video(spec: str) -> VideoSource:
    """Open INPUT: a folder of frames, a video file, a camera index ("0") or a stream URL ("rtsp://...").

    Raises:
        SafelandError: no such file, an unreadable video, or one with no frame; a folder with a frame that is not
            an image or not of the first frame's size.
    """
    import cv2

    text = str(spec)
    path = Path(text)
    if path.is_dir():
        from safeland.io import numbered_images

        paths = [p for _, p in numbered_images(path, option="INPUT")]
        source = VideoSource(text, "folder", None, _check_folder(text, paths), len(paths))
        source._frames = _folder_frames(paths, source)
        return source
    if re.fullmatch(r"\d+", text):
        kind, target = "camera", int(text)
    elif "://" in text:
        kind, target = "stream", text
    else:
        if not path.is_file():
            raise SafelandError(f"INPUT {text}: no such file or folder; pass a video file, a folder of frames, a "
                                "camera index (0) or a stream URL")
        kind, target = "file", str(path)
    cap = cv2.VideoCapture(target)
    if not cap.isOpened():
        cap.release()
        raise SafelandError(f"INPUT {text}: cannot be opened as a video ({kind}); check that it is a video file "
                            "OpenCV's FFmpeg reads (mp4, mov, avi), or the camera index / URL")
    ok, bgr = cap.read()
    if not ok or bgr is None:
        cap.release()
        raise SafelandError(f"INPUT {text}: holds no readable frame; check the file (is it empty or truncated?)")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if kind == "file" else 0
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    source = VideoSource(text, kind, fps if MIN_FPS <= fps <= MAX_FPS else None, (rgb.shape[1], rgb.shape[0]),
                         count if count > 0 else None)
    source._frames = _capture_frames(cap, rgb, source)
    return source
