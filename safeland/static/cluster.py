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
file system; on a local cluster any folder). A run's outputs appear together at its end: workers write them
into a staging folder in the output folder, renamed into place once every photo is mapped, so a photo that
fails leaves one error naming it and none of the run's outputs.
"""

from __future__ import annotations

import contextlib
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
    """One Dask task: map (source, stem) pairs into `out_dir` (the run's staging folder) on this worker;
    returns the file names written and timings. Any failure is one SafelandError naming the photo."""
    from safeland.static.mapping import map_photos, output_paths

    pred = _predictor(key)
    before = pred.network_s
    done: list[str] = []
    try:
        times = map_photos(pred, jobs, out_dir, save, pictures=pictures, read=_read_source, writers=writers,
                           on_result=lambda source, stem, smap: done.append(source))
    except SafelandError:
        raise
    except Exception as exc:  # noqa: BLE001 - a worker's bug or a photo the model cannot take: name the photo
        source = next((s for s, _ in jobs if s not in done), jobs[-1][0])
        raise SafelandError(f"{source}: mapping it failed on a worker ({type(exc).__name__}: {exc})") from None
    files = [p.name for _, stem in jobs for p in output_paths(out_dir, stem, save, pictures)]
    return {"files": files, "n": times.n, "wall_s": times.wall_s, "network_s": pred.network_s - before}


# The run's outputs are written into a staging folder inside out_dir, `.safeland-tmp-<pid>-cluster-<random>`,
# and renamed into out_dir together once every photo is mapped: a failed run leaves none of its outputs.
STAGING = "cluster-"


def _staging_folder(out_dir: Path) -> Path:
    """A new staging folder in `out_dir`; those of runs whose process is gone are removed first."""
    import re
    import shutil
    import tempfile

    from safeland.io import TEMP_PREFIX, process_alive

    for old in out_dir.glob(f"{TEMP_PREFIX}*-{STAGING}*"):
        m = re.match(re.escape(TEMP_PREFIX) + r"(\d+)-", old.name)
        if old.is_dir() and m and not process_alive(int(m.group(1))):
            shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{os.getpid()}-{STAGING}", dir=out_dir))


def _connect(distributed, address: str | None):
    """(client, own cluster or None) for `address`."""
    import logging

    if not address:
        raise SafelandError("address is missing; pass local:N, tcp://HOST:PORT or a distributed.Client")
    if address.startswith("local:"):
        try:
            n = int(address.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise SafelandError(f"address {address}: local:N needs a positive number of workers, e.g. local:2")
        # the workers' own logs (a failed task's traceback) stay quiet: the failure is raised here, in one line
        own = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=logging.CRITICAL)
        return distributed.Client(own), own
    try:
        return distributed.Client(address, timeout=30), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise SafelandError(f"address {address}: no Dask scheduler answers there ({exc.__class__.__name__});"
                            " start one (dask scheduler) or use local:N") from None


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
            message names it). The outputs are written into a staging folder in `out_dir` and renamed into
            place together only once every photo is mapped, so a failed run leaves none of its outputs.
    """
    try:
        import distributed
    except ImportError:
        raise missing_extra("distributed", "cluster") from None
    import shutil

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
    out = Path(out_dir)
    key = (str(model), backend, int(tile_px), threads, rank_threshold)
    jobs = list(zip(sources, stems))
    batches = [jobs[i:i + batch_size] for i in range(0, len(jobs), batch_size)]
    own = own_client = None
    if client is None:
        client, own = _connect(distributed, address)
        own_client = client
    stage = None
    futures: list = []
    try:
        try:
            out.mkdir(parents=True, exist_ok=True)  # only once the cluster answers
            stage = _staging_folder(out)
        except OSError as exc:
            raise SafelandError(f"out_dir {out}: cannot write there ({exc.strerror or exc}); choose another "
                                "folder") from None
        futures = [client.submit(map_batch, b, str(stage.resolve()), key, save, writers, pictures, pure=False)
                   for b in batches]
        results = client.gather(futures)
        written = [out / f for r in results for f in r["files"]]
        for name in written:  # all photos mapped: their outputs move into place together
            try:
                os.replace(stage / name.name, name)
            except OSError as exc:
                raise SafelandError(f"{name}: cannot be written ({exc.strerror or exc}); check the output "
                                    "folder") from None
    except BaseException:
        with contextlib.suppress(Exception):  # tasks not started yet never start
            client.cancel(futures)
        raise
    finally:
        if own_client is not None:
            own_client.close()
        if own is not None:
            own.close()
        if stage is not None:  # after the workers of a local cluster are gone: none writes into it any more
            shutil.rmtree(stage, ignore_errors=True)
    return [str(p) for p in written]
