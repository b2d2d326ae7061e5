"""Mapping photos on a Dask cluster, for surveys past one machine (extra `cluster`:
`pip install "safeland[cluster]"`, i.e. dask[distributed]).

    from safeland.static.cluster import map_on_dask
    written = map_on_dask(["s3://bucket/flight1/0001.jpg", ...], "/shared/maps", address="tcp://sched:8786")
    written = map_on_dask(paths, "maps", address="local:2")      # a local cluster of 2 worker processes

The photos are cut into batches; each batch is one Dask task, which maps its photos with the same
overlapped pipeline as `safeland map` (`safeland.static.mapping.map_photos`) and writes the same files. Each worker
process loads the model once (the ONNX export comes from the cache of `safeland.models.onnx`) and keeps it for
all its tasks. Sources are local paths or fsspec URIs (`s3://`, `gs://`, `http(s)://`, `file://`, ...;
remote protocols need their fsspec package, e.g. s3fs); a URI is copied into a worker-local temporary file
and read with `safeland.io.read_image`. The output folder must be one every worker can write (a shared
file system; on a local cluster any folder).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path, PurePosixPath

from safeland.errors import SafelandError, missing_extra
from safeland.io import check_picture_format
from safeland.static.mapping import DEFAULT_SAVE, PICTURE_FORMAT, check_save

_PREDICTORS: dict[tuple, object] = {}  # per worker process: the loaded model for each set of arguments
_LOCK = threading.Lock()


def source_stem(source: str) -> str:
    """Output stem of a path or URI: its file name without the suffix (`s3://b/x/0001.jpg` -> `0001`)."""
    name = PurePosixPath(source.split("://", 1)[-1].split("?", 1)[0]).stem if "://" in source else Path(source).stem
    if not name:
        raise SafelandError(f"{source}: names no file; pass photo files or URIs of photo files")
    return name


def _predictor(key: tuple):
    from safeland.static.predictor import Predictor

    with _LOCK:
        if key not in _PREDICTORS:
            model, backend, tile_px, threads, rank_threshold = key
            _PREDICTORS[key] = Predictor.load(model, backend=backend, tile_px=tile_px, threads=threads,
                                              rank_threshold=rank_threshold)
        return _PREDICTORS[key]


def _read_source(source: str, stem: str):
    from safeland.io import read_image

    if "://" not in source or source.startswith("file://"):
        return read_image(source[len("file://"):] if source.startswith("file://") else source), None
    import tempfile

    import fsspec

    with tempfile.TemporaryDirectory(prefix="safeland-") as tmp:
        local = Path(tmp) / f"{stem}{PurePosixPath(source.split('?', 1)[0]).suffix}"
        try:
            with fsspec.open(source, "rb") as src, open(local, "wb") as dst:
                while block := src.read(1 << 22):
                    dst.write(block)
        except (OSError, ValueError, ImportError) as exc:
            raise SafelandError(f"{source}: cannot be read ({exc.__class__.__name__}: {exc}); check the URI and "
                                "that its fsspec protocol package is installed") from None
        return read_image(local), None


def map_batch(jobs: list[tuple[str, str]], out_dir: str, key: tuple, save: tuple[str, ...], writers: int = 2,
              pictures: str = PICTURE_FORMAT) -> dict:
    """One Dask task: map (source, stem) pairs into `out_dir` on this worker; returns files and timings."""
    from safeland.static.mapping import map_photos, output_paths

    pred = _predictor(key)
    before = pred.network_s
    times = map_photos(pred, jobs, out_dir, save, pictures=pictures, read=_read_source, writers=writers)
    files = [str(p) for _, stem in jobs for p in output_paths(out_dir, stem, save, pictures)]
    return {"files": files, "n": times.n, "wall_s": times.wall_s, "network_s": pred.network_s - before}


def map_on_dask(sources, out_dir: str | os.PathLike, *, address: str | None = None, client=None,
                model: str = "default", backend: str = "auto", save=DEFAULT_SAVE, pictures: str = PICTURE_FORMAT,
                tile_px: int = 512, threads: int | None = 1, rank_threshold: float | None = None,
                batch_size: int = 4, writers: int = 2) -> list[str]:
    """Map photos on a Dask cluster; the same files as `safeland map` (see the module docstring).

    Args:
        sources: local paths or fsspec URIs of photos; their file names (stems) must differ.
        out_dir: output folder, reachable by every worker.
        address: "local:N" starts a local cluster of N single-threaded worker processes for this call;
            "tcp://HOST:PORT" joins a running scheduler. Or pass a `distributed.Client` as `client`.
        model, backend, tile_px, rank_threshold: as `Predictor.load`; threads: inference threads per worker.
        save: outputs per photo (`safeland.static.mapping.check_save`); pictures: their format, "jpg" or "png".
        batch_size: photos per task (each task overlaps its reads, inference and writes).

    Returns:
        the files written, in the order of `sources`.

    Raises:
        SafelandError: missing extra, bad address, colliding names, or the first photo that fails (its
            message names it; photos finished before it keep their complete outputs).
    """
    try:
        import distributed
    except ImportError:
        raise missing_extra("distributed", "cluster") from None
    save = check_save(save)
    check_picture_format(pictures)
    sources = [str(s) for s in sources]
    if not sources:
        raise SafelandError("sources is empty; pass at least one photo path or URI")
    stems = [source_stem(s) for s in sources]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise SafelandError(f"several sources share the name {dup[0]!r}; their outputs would collide")
    if batch_size < 1:
        raise SafelandError(f"batch_size must be at least 1, got {batch_size}")
    out_dir = str(Path(out_dir))
    key = (str(model), backend, int(tile_px), threads, rank_threshold)
    jobs = list(zip(sources, stems))
    batches = [jobs[i:i + batch_size] for i in range(0, len(jobs), batch_size)]
    own = own_client = None
    if client is None:
        if not address:
            raise SafelandError("address is missing; pass local:N, tcp://HOST:PORT or a distributed.Client")
        if address.startswith("local:"):
            try:
                n = int(address.split(":", 1)[1])
            except ValueError:
                n = 0
            if n < 1:
                raise SafelandError(f"address {address}: local:N needs a positive number of workers, e.g. local:2")
            own = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None)
            client = own_client = distributed.Client(own)
        else:
            try:
                client = own_client = distributed.Client(address, timeout=30)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SafelandError(f"address {address}: no Dask scheduler answers there ({exc.__class__.__name__});"
                                    " start one (dask scheduler) or use local:N") from None
    try:
        Path(out_dir).mkdir(parents=True, exist_ok=True)  # only once the cluster answers
        futures = [client.submit(map_batch, b, out_dir, key, save, writers, pictures, pure=False) for b in batches]
        results = client.gather(futures)
    finally:
        if own_client is not None:
            own_client.close()
        if own is not None:
            own.close()
    return [f for r in results for f in r["files"]]
