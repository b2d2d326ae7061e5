"""Safety maps of many photos at the speed of the network: the outputs of `safeland map` and the overlapped
read -> predict -> write pipeline behind it.

    from safeland.mapping import DEFAULT_SAVE, overlapped, write_map_outputs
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
- `heat`    `<stem>_heat.png`: RGB heat map of the score (a picture).
- `overlay` `<stem>_overlay.png`: rank colours blended on the photo (a picture).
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

# name -> file suffix, in the order they are written
OUTPUTS = {"ranks": "_ranks.png", "score": "_score.png", "heat": "_heat.png", "overlay": "_overlay.png",
           "npz": ".npz"}
DEFAULT_SAVE = ("ranks", "overlay", "npz")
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


def output_paths(out_dir: str | os.PathLike, stem: str, save=DEFAULT_SAVE) -> list[Path]:
    """The files `write_map_outputs` writes for one photo."""
    return [Path(out_dir) / f"{stem}{OUTPUTS[n]}" for n in check_save(save)]


def write_map_outputs(out_dir: str | os.PathLike, stem: str, rgb, smap, save=DEFAULT_SAVE, *,
                      npz_dtype="float16", compress_level: int = COMPRESS_LEVEL) -> list[Path]:
    """Encode and write the chosen outputs of one safety map (atomically, each through `safeland.io`).

    rgb: the photo (uint8 (H, W, 3)) for the overlay; smap: its `SafetyMap`; npz_dtype: of score/confidence.
    """
    import numpy as np

    from safeland import viz
    from safeland.io import write_npz, write_png

    save = check_save(save)
    out_dir = Path(out_dir)
    written = []
    for name in save:
        path = out_dir / f"{stem}{OUTPUTS[name]}"
        if name == "ranks":
            write_png(path, np.asarray(smap.ranks, np.uint8), palette=_level_palette(smap.levels),
                      compress_level=compress_level)
        elif name == "score":
            write_png(path, viz.score_gray(smap.score)[..., 0], compress_level=compress_level)
        elif name == "heat":
            write_png(path, viz.score_heat(smap.score), compress_level=compress_level)
        elif name == "overlay":
            colour = viz.rank_palette(smap.ranks, levels=smap.levels)
            write_png(path, viz.overlay(rgb, colour, alpha=0.5), compress_level=compress_level)
        else:
            arrays = {"ranks": np.asarray(smap.ranks, np.uint8), "score": np.asarray(smap.score, npz_dtype)}
            if smap.confidence is not None:
                arrays["confidence"] = np.asarray(smap.confidence, npz_dtype)
            write_npz(path, compress_level=compress_level, **arrays)
        written.append(path)
    return written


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

    def reader():
        try:
            for item in items:
                if stop.is_set():
                    return
                t = time.perf_counter()
                data = read(item)
                times.add("read_s", time.perf_counter() - t)
                while not stop.is_set():
                    try:
                        q.put((item, data, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
        except BaseException as exc:  # handed to the consumer, raised there
            q.put((None, None, exc))
            return
        q.put(_DONE)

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
