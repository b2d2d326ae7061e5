"""Frames for `safeland video`: a video file (mp4/mov/avi... through OpenCV's FFmpeg), a folder of frames, or a
live camera index / stream URL."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from safeland.errors import SafelandError

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".ts")


@dataclass
class VideoSource:
    """An opened input: `frames()` yields uint8 RGB frames in order; `fps` is the frame rate (None = unknown)."""

    name: str
    kind: str  # "file", "folder", "camera", "stream"
    fps: float | None
    size: tuple[int, int]  # (width, height) of the first frame
    count: int | None  # frames, where known
    _frames: Iterator[np.ndarray]

    def frames(self) -> Iterator[np.ndarray]:
        return self._frames


def _capture_frames(cap, first: np.ndarray, name: str) -> Iterator[np.ndarray]:
    import cv2

    try:
        yield first
        while True:
            ok, bgr = cap.read()
            if not ok or bgr is None:
                return
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def _folder_frames(paths: list[Path]) -> Iterator[np.ndarray]:
    from safeland.io import read_image

    for p in paths:
        yield read_image(p)


def open_video(spec: str) -> VideoSource:
    """Open INPUT: a folder of frames, a video file, a camera index ("0") or a stream URL ("rtsp://...").

    Raises:
        SafelandError: no such file, an unreadable video, or one with no frame.
    """
    import cv2

    text = str(spec)
    path = Path(text)
    if path.is_dir():
        from safeland.io import check_images, numbered_images

        images = numbered_images(path, option="INPUT")
        (size,) = check_images([images[0][1]])
        return VideoSource(text, "folder", None, tuple(size), len(images), _folder_frames([p for _, p in images]))
    if re.fullmatch(r"\d+", text):
        kind, source = "camera", int(text)
    elif "://" in text:
        kind, source = "stream", text
    else:
        if not path.is_file():
            raise SafelandError(f"INPUT {text}: no such file or folder; pass a video file, a folder of frames, a "
                                "camera index (0) or a stream URL")
        kind, source = "file", str(path)
    cap = cv2.VideoCapture(source)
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
    return VideoSource(text, kind, fps if 0 < fps < 1000 else None, (rgb.shape[1], rgb.shape[0]), count or None,
                       _capture_frames(cap, rgb, text))
