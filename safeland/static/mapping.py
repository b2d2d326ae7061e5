"""Safety maps of many photos at the speed of the network: the outputs of `safeland map` and the overlapped
read -> predict -> write pipeline behind it.

    from safeland.static.mapping import DEFAULT_SAVE, overlapped, write_map_outputs
    for path, smap in overlapped(paths, read=read_image, compute=lambda p, rgb: pred.predict(rgb),
                                 write=lambda p, rgb, smap: write_map_outputs(out, Path(p).stem, rgb, smap)):
        ...

`overlapped` decodes the next photos in a reader thread and encodes/writes finished ones in a small thread
pool while the calling thread runs the network, so on a 2-core machine PNG/zlib encoding (which releases the
GIL) and JPEG decoding run beside inference instead of after it. Results come back in input order; queues
are bounded, so memory stays a few photos deep however long the list is.

What each output keeps (docs/throughput.md):
- `ranks`   `<stem>_ranks.png`: indexed (palette) PNG, the pixel values are the ranks 0..4 (255 unknown),
            shown in the rank colours: exact.
- `score`   `<stem>_score.png`: 8-bit gray, score rounded to 1/255.
- `heat`    `<stem>_heat.jpg`: RGB heat map of the score (a picture).
- `overlay` `<stem>_overlay.jpg`: rank colours blended on the photo (a picture).
The pictures (heat, overlay, and `--sites`' sites picture) are JPEG by default (`pictures="jpg"`, quality
`safeland.io.JPEG_QUALITY`; much faster to encode than a PNG) or lossless PNG (`pictures="png"`).
- `npz`     `<stem>.npz`: `ranks` uint8 (exact), `score` and `confidence` float16 (absolute error <= 2.5e-4
            on [0, 1]; float32 with `npz_dtype=np.float32`).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

from safeland.errors import SafelandError

# name -> file suffix, in the order they are written; the pictures' suffixes end in their format's extension
OUTPUTS = {"ranks": "_ranks.png", "score": "_score.png", "heat": "_heat", "overlay": "_overlay", "npz": ".npz"}
PICTURES = ("heat", "overlay")
DEFAULT_SAVE = ("ranks", "overlay", "npz")
PICTURE_FORMAT = "jpg"  # of the pictures (safeland.io.PICTURE_FORMATS)
# zlib level of the PNGs and the .npz: level 1 is ~3x faster than the default 6 for ~10-25% larger files.
COMPRESS_LEVEL = 1


def check_save(save) -> tuple[str, ...]:
    """Validate output names (a comma-separated string or a sequence; "all" = every output)."""
    names = [s.strip() for s in save.split(",")] if isinstance(save, str) else [str(s) for s in save]
    if names == ["all"]:
        return tuple(OUTPUTS)
    bad = [n for n in names if n not in OUTPUTS]
    if bad or not names or len(set(names)) != len(names):
        raise SafelandError(f"save must name each output once among {', '.join(OUTPUTS)} (or all), "
                            f"got {','.join(names) if names else 'nothing'}")
    return tuple(n for n in OUTPUTS if n in names)


def output_suffix(name: str, pictures: str = PICTURE_FORMAT) -> str:
    """The file suffix of output `name` (a picture's ends in `pictures`' extension)."""
    from safeland.io import check_picture_format

    return OUTPUTS[name] + (f".{check_picture_format(pictures)}" if name in PICTURES else "")


def output_paths(out_dir: str | os.PathLike, stem: str, save=DEFAULT_SAVE, pictures: str = PICTURE_FORMAT) -> list[Path]:
    """The files `write_map_outputs` writes for one photo."""
    return [Path(out_dir) / f"{stem}{output_suffix(n, pictures)}" for n in check_save(save)]


def write_map_outputs(out_dir: str | os.PathLike, stem: str, rgb, smap, save=DEFAULT_SAVE, *,
                      pictures: str = PICTURE_FORMAT, npz_dtype="float16",
                      compress_level: int = COMPRESS_LEVEL) -> list[Path]:
    """Encode and write the chosen outputs of one safety map, as one set: the files are renamed into place
    together at the end (`safeland.io.atomic_paths`), so a killed run leaves each photo's outputs complete or
    absent.

    rgb: the photo (uint8 (H, W, 3)) for the overlay; smap: its `SafetyMap`; pictures: "jpg" or "png" (heat,
    overlay); npz_dtype: of score/confidence.
    """
    import numpy as np

    from safeland import viz
    from safeland.io import atomic_paths, save_npz, save_picture, save_png

    save = check_save(save)
    dests = output_paths(out_dir, stem, save, pictures)
    with atomic_paths(dests) as tmps:
        for name, path in zip(save, tmps):
            if name == "ranks":
                save_png(path, np.asarray(smap.ranks, np.uint8), palette=_level_palette(smap.levels),
                         compress_level=compress_level)
            elif name == "score":
                save_png(path, viz.score_gray(smap.score)[..., 0], compress_level=compress_level)
            elif name == "heat":
                save_picture(path, viz.score_heat(smap.score), pictures, compress_level=compress_level)
            elif name == "overlay":
                colour = viz.rank_palette(smap.ranks, levels=smap.levels)
                save_picture(path, viz.overlay(rgb, colour, alpha=0.5), pictures, compress_level=compress_level)
            else:
                arrays = {"ranks": np.asarray(smap.ranks, np.uint8), "score": np.asarray(smap.score, npz_dtype)}
                if smap.confidence is not None:
                    arrays["confidence"] = np.asarray(smap.confidence, npz_dtype)
                save_npz(path, compress_level=compress_level, **arrays)
    return dests


def _level_palette(levels: int):
    """The PNG palette that shows rank indices in the rank colours (`viz.rank_palette`)."""
    import numpy as np

    from safeland import viz

    return viz.rank_palette(np.arange(256, dtype=np.uint8), levels=levels)


# ------------------------------------------------------------------------------------------- pipeline
@dataclass
class StageTimes:
    """Seconds spent per stage over a run (summed over threads: stages overlap, so they exceed `wall_s`)."""

    read_s: float = 0.0
    compute_s: float = 0.0
    write_s: float = 0.0
    wall_s: float = 0.0
    n: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, stage: str, seconds: float) -> None:
        with self.lock:
            setattr(self, stage, getattr(self, stage) + seconds)

    @property
    def per_second(self) -> float:
        return self.n / self.wall_s if self.wall_s > 0 else 0.0


_DONE = object()


def overlapped(items: Iterable, read: Callable, compute: Callable, write: Callable | None = None, *,
               prefetch: int = 2, writers: int = 2, times: StageTimes | None = None) -> Iterator[tuple]:
    """Run `read(item)`, `compute(item, data)` and `write(item, data, result)` over `items` with the three
    stages overlapped; yield `(item, result)` in input order once the item's result is computed.

    `read` runs in one prefetch thread (up to `prefetch` items ahead), `compute` in the calling thread,
    `write` in a pool of `writers` threads (at most 2 x `writers` results wait there). The first exception of
    any stage stops the run and is raised here after the writes already started have finished (each write is
    atomic, so nothing is left half-written).
    """
    times = times if times is not None else StageTimes()
    q: queue.Queue = queue.Queue(maxsize=max(1, prefetch))
    stop = threading.Event()
    start = time.perf_counter()

    def hand_over(entry) -> None:
        while not stop.is_set():  # the consumer may have stopped: never block for good
            try:
                q.put(entry, timeout=0.1)
                return
            except queue.Full:
                continue

    def reader():
        try:
            for item in items:
                if stop.is_set():
                    return
                t = time.perf_counter()
                data = read(item)
                times.add("read_s", time.perf_counter() - t)
                hand_over((item, data, None))
        except BaseException as exc:  # handed to the consumer, raised there
            hand_over((None, None, exc))
            return
        hand_over(_DONE)

    def timed_write(item, data, result):
        t = time.perf_counter()
        write(item, data, result)
        times.add("write_s", time.perf_counter() - t)

    thread = threading.Thread(target=reader, name="safeland-read", daemon=True)
    thread.start()
    pending: deque = deque()
    pool = ThreadPoolExecutor(max_workers=max(1, writers), thread_name_prefix="safeland-write") if write else None
    try:
        while True:
            got = q.get()
            if got is _DONE:
                break
            item, data, exc = got
            if exc is not None:
                raise exc
            t = time.perf_counter()
            result = compute(item, data)
            times.add("compute_s", time.perf_counter() - t)
            if pool is not None:
                pending.append(pool.submit(timed_write, item, data, result))
                while len(pending) > 2 * max(1, writers):
                    pending.popleft().result()
                while pending and pending[0].done():
                    pending.popleft().result()
            times.n += 1
            yield item, result
        while pending:
            pending.popleft().result()
    finally:
        stop.set()
        while True:  # unblock the reader if it waits on a full queue
            try:
                q.get_nowait()
            except queue.Empty:
                break
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        times.wall_s = time.perf_counter() - start


def map_photos(predictor, jobs, out_dir: str | os.PathLike, save=DEFAULT_SAVE, *, pictures: str = PICTURE_FORMAT,
               read: Callable | None = None,
               predict: Callable | None = None, after: Callable | None = None, writers: int = 2,
               on_result: Callable | None = None, times: StageTimes | None = None) -> StageTimes:
    """Map photos into `out_dir` with reading, inference and writing overlapped (see `overlapped`).

    Args:
        predictor: a `safeland.static.predictor.Predictor`.
        jobs: (path, stem) pairs; outputs are named after the stem.
        save: output names (`check_save`).
        pictures: format of the pictures, "jpg" or "png".
        read: `f(path, stem) -> (rgb, dfi)`; default `safeland.io.read_image` and no DFI.
        predict: `f(rgb, dfi) -> (map written, map for `after`)`; default `(predictor.predict(rgb, dfi), None)`.
        after: `f(rgb, second map, stem)` run in the writer threads after the outputs (e.g. landing sites).
        on_result: `f(path, stem, map)` in the calling thread as each map is ready (progress, logging).

    Returns:
        the `StageTimes` of the run (`predictor.network_s` holds the network's share).
    """
    from safeland.io import read_image

    save = check_save(save)
    read = read or (lambda path, stem: (read_image(path), None))
    predict = predict or (lambda rgb, dfi: (predictor.predict(rgb, dfi), None))

    def write(job, data, maps):
        write_map_outputs(out_dir, job[1], data[0], maps[0], save, pictures=pictures)
        if after is not None:
            after(data[0], maps[1], job[1])

    times = times if times is not None else StageTimes()
    for (path, stem), maps in overlapped(list(jobs), lambda job: read(*job), lambda job, data: predict(*data),
                                         write, writers=writers, times=times):
        if on_result is not None:
            on_result(path, stem, maps[0])
    return times


# ------------------------------------------------------------------------------------ large orthophotos
# A photo above this many pixels is mapped in windows: shrunk whole to the network's working resolution it
# would lose every object (a 10000 px orthophoto at 448 px: 22 photo px per model px), and its full-size
# float maps would need gigabytes.
LARGE_PHOTO_PX = 36_000_000
WINDOW_PX = 1000          # a window is mapped as a photo of this size would be (the training photos' scale)
WINDOW_OVERLAP_PX = 128   # windows overlap; each keeps the part nearer its own centre
PREVIEW_PX = 4096         # long side of the pictures (overlay, score, heat) of a windowed map


def window_bounds(size: int, window: int, overlap: int) -> list[tuple[int, int, int, int]]:
    """(start, stop, keep_start, keep_stop) of overlapping windows along one axis: window i is read over
    [start, stop) and supplies [keep_start, keep_stop), cut at the middle of each overlap; the kept parts
    tile [0, size) exactly."""
    from safeland.static.predictor import _tile_starts

    window = min(window, size)
    starts = _tile_starts(size, window, overlap)
    cuts = [0] + [(starts[i] + starts[i - 1] + window) // 2 for i in range(1, len(starts))] + [size]
    return [(s, s + window, cuts[i], cuts[i + 1]) for i, s in enumerate(starts)]


def read_large_photo(path: str | os.PathLike):
    """A large photo as RGB uint8 (H, W, 3) holding one copy of its pixels at the peak.

    `safeland.io.read_image` passes through PIL's decoded image, a converted copy and the array (about 4.5x
    the pixels at its peak: 1.4 GB for a 10000 px square orthophoto); OpenCV decodes 8-bit RGB files straight
    into the array, converted to RGB in place. The file is first checked by `safeland.io.check_images`
    (the same header checks and image-size limit as every other reader); other modes (16-bit, gray, palette,
    alpha) and files OpenCV cannot decode go through `read_image`.
    """
    import cv2

    from safeland.io import check_images, read_image

    check_images([path])
    from PIL import Image

    with Image.open(path) as img:
        mode = img.mode
    arr = cv2.imread(str(path), cv2.IMREAD_COLOR) if mode == "RGB" else None
    if arr is None:
        return read_image(path)
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB, dst=arr)


def map_in_windows(predictor, rgb, out_dir: str | os.PathLike, stem: str, save=DEFAULT_SAVE, *,
                   pictures: str = PICTURE_FORMAT, window_px: int = WINDOW_PX, overlap_px: int | None = None,
                   preview_px: int = PREVIEW_PX,
                   npz_dtype="float16", compress_level: int = COMPRESS_LEVEL) -> list[Path]:
    """Map a large photo (an orthophoto) window by window with memory bounded by the window, not the photo.

    Each `window_px` window is predicted as a photo of that size would be (`Predictor.predict`), so the ground
    scale the network sees is that of a `window_px` photo. Full-resolution maps are assembled in memory-mapped
    files beside the outputs (ranks 1 byte a pixel, score and confidence 2 each) and written from there:
    `ranks` (indexed PNG) and `npz` at full resolution; `overlay`, `score` and `heat` as pictures whose long
    side is at most `preview_px` (readable; a 10000 px RGB PNG is not). Windows overlap by `overlap_px`
    (default min(128, window_px / 4)). Returns the files written.
    """
    import tempfile

    import cv2
    import numpy as np

    from safeland import viz
    from safeland.io import atomic_path, check_picture_format, write_picture, write_png

    save = check_save(save)
    check_picture_format(pictures)
    overlap_px = min(WINDOW_OVERLAP_PX, window_px // 4) if overlap_px is None else overlap_px
    if predictor.input_mode != "rgb":
        raise SafelandError(f"windowed mapping runs rgb-mode models only; this one is {predictor.input_mode}")
    if window_px < 64 or not (0 <= overlap_px < window_px // 2):
        raise SafelandError(f"window_px must be at least 64 and overlap_px in [0, window_px / 2), got "
                            f"{window_px} and {overlap_px}")
    h, w = rgb.shape[:2]
    out_dir = Path(out_dir)
    written = []
    with tempfile.TemporaryDirectory(prefix=f".{stem}.", dir=out_dir) as tmp:
        fmt = np.lib.format
        ranks = fmt.open_memmap(Path(tmp) / "ranks.npy", mode="w+", dtype=np.uint8, shape=(h, w))
        score = fmt.open_memmap(Path(tmp) / "score.npy", mode="w+", dtype=npz_dtype, shape=(h, w))
        conf = fmt.open_memmap(Path(tmp) / "confidence.npy", mode="w+", dtype=npz_dtype, shape=(h, w))
        s = min(1.0, preview_px / max(h, w))  # the pictures are assembled small, window by window
        ph, pw = max(1, round(h * s)), max(1, round(w * s))
        small_score = np.zeros((ph, pw), np.float32)
        small_ranks = np.zeros((ph, pw), np.uint8)
        photo = np.zeros((ph, pw, 3), np.uint8)
        for y0, y1, ky0, ky1 in window_bounds(h, window_px, overlap_px):
            for x0, x1, kx0, kx1 in window_bounds(w, window_px, overlap_px):
                window = np.ascontiguousarray(rgb[y0:y1, x0:x1])
                m = predictor.predict(window)
                keep = (slice(ky0 - y0, ky1 - y0), slice(kx0 - x0, kx1 - x0))
                ranks[ky0:ky1, kx0:kx1] = m.ranks[keep]
                score[ky0:ky1, kx0:kx1] = m.score[keep]
                conf[ky0:ky1, kx0:kx1] = m.confidence[keep]
                py0, py1, px0, px1 = round(ky0 * s), round(ky1 * s), round(kx0 * s), round(kx1 * s)
                if py1 > py0 and px1 > px0:
                    size = (px1 - px0, py1 - py0)
                    small_score[py0:py1, px0:px1] = cv2.resize(m.score[keep], size, interpolation=cv2.INTER_AREA)
                    small_ranks[py0:py1, px0:px1] = cv2.resize(m.ranks[keep], size, interpolation=cv2.INTER_NEAREST)
                    photo[py0:py1, px0:px1] = cv2.resize(window[keep], size, interpolation=cv2.INTER_AREA)
        for name in save:
            path = out_dir / f"{stem}{output_suffix(name, pictures)}"
            if name == "ranks":
                write_png(path, ranks, palette=_level_palette(predictor.levels), compress_level=compress_level)
            elif name == "npz":
                import zipfile

                with atomic_path(path) as tmp_npz, zipfile.ZipFile(tmp_npz, "w", zipfile.ZIP_DEFLATED,
                                                                   compresslevel=compress_level) as zf:
                    for key, arr in (("ranks", ranks), ("score", score), ("confidence", conf)):
                        with zf.open(f"{key}.npy", "w", force_zip64=True) as fh:
                            fmt.write_array(fh, arr, allow_pickle=False)
            else:
                if name == "score":
                    write_png(path, viz.score_gray(small_score)[..., 0], compress_level=compress_level)
                else:
                    picture = viz.overlay(photo, viz.rank_palette(small_ranks, levels=predictor.levels), 0.5) \
                        if name == "overlay" else viz.score_heat(small_score)
                    write_picture(path, picture, pictures, compress_level=compress_level)
            written.append(path)
        del ranks, score, conf  # close the memory maps before their folder goes
    return written
