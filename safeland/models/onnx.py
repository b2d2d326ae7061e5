"""ONNX export of a safety model and the onnxruntime runner used by `Predictor(backend="onnx")`.

What is exported is `safeland.models.InferenceWrapper(model)`: inputs `image` float32 (1,3,H,W) in [0,1]
(plus `dfi` for the dfi/fusion modes), outputs `score` float32 (1,H,W), `ranks` int64 (1,H,W) and
`confidence` float32 (1,H,W), decoding included, so both backends return the same maps.

Height and width are dynamic axes (any multiple of 32): the TorchScript-based exporter (`dynamo=False`)
traces the model's size-relative resizes into shape-driven ONNX ops, and `export_onnx` checks the result at
two sizes against PyTorch before it writes the file. The safeland metadata (levels, input mode, working
resolution) is stored in the ONNX file's `metadata_props` under the key "safeland" as JSON.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from safeland.errors import SafelandError, missing_extra
from safeland.machine import cap_threads
from safeland.io import PACKAGE_DIR, WEIGHTS_DIR, atomic_path

OPSET = 17
PARITY_ATOL = 1e-4


def _require_onnxruntime():
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        raise missing_extra("onnxruntime", "onnx") from None
    return onnxruntime


def model_metadata(model, config: dict | None = None, extra: dict | None = None) -> dict:
    """The facts a runner needs beside the weights (levels, modes, working resolution, ground resolutions).

    The working resolution is the checkpoint's `extra["inference_short_px"]` when set (a short side chosen
    on validation after training), else the short side the model was trained at (config data section).
    """
    resize = (extra or {}).get("inference_short_px")
    if resize is None and config:
        data = config.get("data") or {}
        resize = data.get("resize_short_px")
        if resize is None and data.get("resize_px") is not None:  # a fixed (h, w): its short side
            r = data["resize_px"]
            resize = int(min(r)) if isinstance(r, (list, tuple)) else int(r)
    return {"format": "safeland-onnx", "version": 1, "spec": model.spec, "output_kind": model.output_kind,
            "levels": int(model.levels), "input_mode": model.input_mode, "resize_short_px": resize,
            "ground": (extra or {}).get("ground")}  # safeland.ground.ModelGround's record, or None


def onnx_bytes(model, *, sample_hw: tuple[int, int] = (256, 256), metadata: dict | None = None) -> bytes:
    """Serialise `InferenceWrapper(model)` to ONNX bytes with dynamic height and width.

    Args:
        model: a safeland model (eval mode is set here).
        sample_hw: the (H, W) traced with, multiples of 32.
        metadata: stored as JSON in metadata_props["safeland"]; its "rank_threshold" (default 0.5) is the
            decoding threshold baked into the graph.
    """
    import warnings

    import torch

    try:
        import onnx
    except ImportError:
        raise missing_extra("onnx", "onnx") from None
    from safeland.models import InferenceWrapper

    model = model.float().eval()
    wrapper = InferenceWrapper(model, rank_threshold=(metadata or {}).get("rank_threshold", 0.5)).eval()
    h, w = sample_hw
    image = torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(0))
    needs_dfi = model.input_mode != "rgb"
    args = (image, torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(1))) if needs_dfi else (image,)
    names = ["image", "dfi"] if needs_dfi else ["image"]
    dyn = {n: {2: "height", 3: "width"} for n in names}
    dyn.update({n: {1: "height", 2: "width"} for n in ("score", "ranks", "confidence")})
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # tracer warnings about Python-side shape arithmetic
        torch.onnx.export(wrapper, args, buf, input_names=names, output_names=["score", "ranks", "confidence"],
                          dynamic_axes=dyn, opset_version=OPSET, dynamo=False, do_constant_folding=True)
    proto = onnx.load_from_string(buf.getvalue())
    if metadata is not None:
        entry = proto.metadata_props.add()
        entry.key = "safeland"
        entry.value = json.dumps(metadata)
    return proto.SerializeToString()


# onnxruntime's intra-op threads spin while they wait for work by default. On a small CPU that is shared (the
# other stages of the video chain run beside the models, in worker threads too; other programs) the spinning
# burns the cores those need: without it `VideoSafety.update` with the shipped detector used 115-135 ms of CPU per
# frame instead of 200-230 and ran more frames per second in six of eight comparisons (docs/video.md, "Speed").
# On an otherwise idle machine spinning can be faster (set this True before loading the models). Results do not
# change. One setting for every safeland ONNX session (safety models and the detector).
ORT_SPINNING = False


def session_options(ort, threads: int | None = None):
    """The onnxruntime session options of every safeland model: all graph optimisations, `threads` intra-op
    threads (None = onnxruntime's default) and no spinning of idle threads (`ORT_SPINNING`)."""
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = cap_threads(int(threads))
        opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if not ORT_SPINNING:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return opts


class OnnxRunner:
    """Runs an exported safety model with onnxruntime on the CPU.

    Args:
        source: path of a .onnx file, or its bytes.
        threads: intra-op threads (None = onnxruntime's default).
    """

    def __init__(self, source: str | os.PathLike | bytes, threads: int | None = None):
        ort = _require_onnxruntime()
        opts = session_options(ort, threads)
        if not isinstance(source, (bytes, bytearray)):
            p = Path(source)
            if not p.is_file():
                raise SafelandError(f"{p}: no such ONNX file; export one first (safeland export, or "
                                    "safeland.models.onnx.export_onnx)")
            source = p.read_bytes()
        try:
            self.session = ort.InferenceSession(bytes(source), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            raise SafelandError(f"the ONNX model cannot be loaded ({exc.__class__.__name__}); is the file corrupt?") \
                from None
        meta = self.session.get_modelmeta().custom_metadata_map.get("safeland")
        self.metadata = json.loads(meta) if meta else {}
        self.input_names = [i.name for i in self.session.get_inputs()]

    def __call__(self, image: np.ndarray, dfi: np.ndarray | None = None):
        """image float32 (1,3,H,W) in [0,1], H and W multiples of 32 -> (score, ranks, confidence) (H,W) arrays."""
        feeds = {"image": np.ascontiguousarray(image, dtype=np.float32)}
        if "dfi" in self.input_names:
            if dfi is None:
                raise SafelandError("this model needs a DFI input (depth, flatness, inclination): pass dfi")
            feeds["dfi"] = np.ascontiguousarray(dfi, dtype=np.float32)
        score, ranks, conf = self.session.run(["score", "ranks", "confidence"], feeds)
        return score[0], ranks[0], conf[0]


def check_parity(model, data: bytes, hw_list=((256, 256), (320, 192)), atol: float = PARITY_ATOL,
                 rank_threshold: float = 0.5) -> dict:
    """Compare PyTorch and onnxruntime on random inputs of several sizes.

    Returns:
        dict with max_score_diff, max_conf_diff and rank_mismatch (pixel count), over all sizes.
    """
    import torch

    from safeland.models import InferenceWrapper

    wrapper = InferenceWrapper(model.float().eval(), rank_threshold=rank_threshold).eval()
    runner = OnnxRunner(data)
    g = torch.Generator().manual_seed(2)
    worst = {"max_score_diff": 0.0, "max_conf_diff": 0.0, "rank_mismatch": 0}
    for h, w in hw_list:
        image = torch.rand(1, 3, h, w, generator=g)
        dfi = torch.rand(1, 3, h, w, generator=g) if model.input_mode != "rgb" else None
        with torch.no_grad():
            s_t, r_t, c_t = wrapper(image, dfi)
        s_o, r_o, c_o = runner(image.numpy(), None if dfi is None else dfi.numpy())
        worst["max_score_diff"] = max(worst["max_score_diff"], float(np.abs(s_t[0].numpy() - s_o).max()))
        worst["max_conf_diff"] = max(worst["max_conf_diff"], float(np.abs(c_t[0].numpy() - c_o).max()))
        worst["rank_mismatch"] += int((r_t[0].numpy().astype(np.int64) != r_o.astype(np.int64)).sum())
    worst["ok"] = worst["max_score_diff"] <= atol and worst["rank_mismatch"] == 0
    return worst


def export_onnx(model, path: str | os.PathLike, *, config: dict | None = None, check: bool = True,
                rank_threshold: float = 0.5) -> dict:
    """Write the model as ONNX (atomically) after checking parity with PyTorch at two sizes.

    Args:
        model: a safeland model, or a checkpoint path / "default" (loaded with `load_model`).
        path: destination .onnx file.
        config: training config whose data section gives the runner's working resolution; read from the
            checkpoint when `model` is a path (with the checkpoint's `extra["inference_short_px"]`, if set).
        check: compare against PyTorch first and refuse to write a model that disagrees.
        rank_threshold: ordinal decoding threshold baked into the file (see `decode`; 0.5 = standard).

    Returns:
        the parity report (see `check_parity`) plus "path" and "size_mb".
    """
    if isinstance(model, (str, os.PathLike)):
        from safeland.models import load_model

        src = model
        model = load_model(src)
        metadata = checkpoint_metadata(model, src, config)
    else:
        metadata = model_metadata(model, config)
    metadata["rank_threshold"] = float(rank_threshold)  # validated by the InferenceWrapper of onnx_bytes
    data = onnx_bytes(model, metadata=metadata)
    report = check_parity(model, data, rank_threshold=metadata["rank_threshold"]) if check else {"ok": True}
    return write_checked_onnx(data, report, path)


def write_checked_onnx(data: bytes, report: dict, path: str | os.PathLike) -> dict:
    """Write ONNX bytes atomically if their parity `report` says ok (else refuse); returns the report with
    "path" and "size_mb" added. Shared by the safety-model and detector exports."""
    if not report["ok"]:
        raise SafelandError(f"the ONNX export disagrees with PyTorch ({report}); not writing {path}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    report.update(path=str(path), size_mb=round(len(data) / 1e6, 2))
    return report


def checkpoint_metadata(model, src, config: dict | None = None) -> dict:
    """`model_metadata` of a model loaded from checkpoint `src` ("default" = the shipped file), from the
    training config and `extra` stored in that file (`config`, if given, replaces the stored one)."""
    from safeland.io import read_torch_file

    try:  # load_model has already read this file safely; here only its metadata is wanted
        state = read_torch_file(resolve_checkpoint_path(src), "re-save it with safeland.models.save_checkpoint")
    except SafelandError:
        state = None
    state = state if isinstance(state, dict) else {}
    return model_metadata(model, config or state.get("config"), state.get("extra"))


def resolve_checkpoint_path(src) -> Path:
    """Path of a checkpoint argument: "default" is the shipped file inside the package."""
    if str(src) == "default":
        return WEIGHTS_DIR / "default.pt"
    return Path(src)


# ------------------------------------------------------------------------------------- cache of exports
# Exporting the shipped model takes ~1.6 s of a 2-core CPU, at every start. The export is a pure function of
# the checkpoint's bytes, the decoding threshold and the code that builds the graph, so it is cached under a
# key of those, in a user cache folder, and checked (SHA-256 of the ONNX bytes) before it is used.
CACHE_ENV = "SAFELAND_CACHE_DIR"


def cache_dir() -> Path:
    """Where exports are cached: $SAFELAND_CACHE_DIR, else $XDG_CACHE_HOME/safeland, else ~/.cache/safeland."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "safeland"


def _sha256_file(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _graph_code_hash() -> str:
    """Hash of the sources that shape the exported graph (models, decoding, this file): a code change
    invalidates the cache even when the version number stays."""
    import hashlib

    h = hashlib.sha256(f"opset{OPSET}".encode())
    for f in sorted((PACKAGE_DIR / "models").glob("*.py")) + [PACKAGE_DIR / "dynamic" / "detect" / "export.py"]:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def onnx_cache_key(checkpoint: str | os.PathLike, rank_threshold: float = 0.5) -> str:
    """Cache key of the ONNX export of a safety-model checkpoint file ("default" = the shipped one)."""
    return _cache_key(resolve_checkpoint_path(checkpoint), repr(float(rank_threshold)))


def _cache_key(checkpoint_path: Path, variant: str) -> str:
    """Key of one export of a checkpoint file: its bytes, what else shapes the graph (`variant`), the code."""
    import hashlib

    parts = f"{_sha256_file(checkpoint_path)}|{variant}|{_graph_code_hash()}"
    return hashlib.sha256(parts.encode()).hexdigest()[:32]


def _read_cached(entry: Path, digest_file: Path) -> bytes | None:
    """The cached bytes if the entry exists and matches its recorded SHA-256, else None (rebuild)."""
    import hashlib

    try:
        data = entry.read_bytes()
        recorded = json.loads(digest_file.read_text(encoding="utf-8"))["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return data if hashlib.sha256(data).hexdigest() == recorded else None


def cached_export(checkpoint_path: Path, variant: str, build, load):
    """`load(onnx bytes)` of a checkpoint file's export, read from the cache, or made by `build(check)` and
    stored there. The one cache behind the safety models and the detector.

    A hit imports neither torch nor onnx. A miss calls `build(check=True)` (export, then parity with PyTorch
    before anything is stored) and writes the entry atomically. An entry that does not match its recorded
    SHA-256, or that `load` refuses (a SafelandError), is rebuilt. Without the checkpoint file (nothing to
    key on) or a writable cache folder the export is used from memory.
    """
    entry = digest_file = None
    if checkpoint_path.is_file():
        key = _cache_key(checkpoint_path, variant)
        folder = cache_dir() / "onnx"
        entry, digest_file = folder / f"{key}.onnx", folder / f"{key}.json"
        data = _read_cached(entry, digest_file)
        if data is not None:
            try:
                return load(data)
            except SafelandError:
                pass  # a damaged entry that still matched its digest file: export again below
    data = build(check=entry is not None)
    if entry is not None:
        _store(entry, digest_file, data)
    return load(data)


def cached_onnx_runner(checkpoint: str | os.PathLike, *, rank_threshold: float | None = None,
                       threads: int | None = None) -> "OnnxRunner":
    """An `OnnxRunner` for a safeland safety-model checkpoint, exported once and then read from the cache
    (`cached_export`: start-up in well under a second on a hit)."""
    thr = 0.5 if rank_threshold is None else rank_threshold

    def build(check: bool) -> bytes:
        from safeland.models import load_model

        net, ckpt = load_model(checkpoint, return_checkpoint=True)  # reports missing / corrupt checkpoints
        meta = model_metadata(net, ckpt.get("config"), ckpt.get("extra"))
        meta["rank_threshold"] = float(thr)  # validated by the InferenceWrapper of onnx_bytes
        data = onnx_bytes(net, metadata=meta)
        if check:
            report = check_parity(net, data, rank_threshold=meta["rank_threshold"])
            if not report["ok"]:
                raise SafelandError(f"the ONNX export of {checkpoint} disagrees with PyTorch ({report}); "
                                    "use backend torch")
        return data

    return cached_export(resolve_checkpoint_path(checkpoint), repr(float(thr)), build,
                         lambda data: OnnxRunner(data, threads=threads))


def _store(entry: Path, digest_file: Path, data: bytes) -> None:
    import hashlib
    import warnings

    try:
        with atomic_path(entry) as tmp:
            tmp.write_bytes(data)
        with atomic_path(digest_file) as tmp:  # written last: an entry without it is never trusted
            tmp.write_text(json.dumps({"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}),
                           encoding="utf-8")
    except OSError as exc:
        warnings.warn(f"cannot cache the ONNX export in {entry.parent} ({exc.strerror}); set {CACHE_ENV} "
                      "to a writable folder to start faster", stacklevel=3)
