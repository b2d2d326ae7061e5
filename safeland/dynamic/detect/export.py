"""ONNX export of a CenterNet detector and its onnxruntime runner (`Detector.load(..., backend="onnx")`).

The graph holds `DetectionExport(model)`: input `image` float32 (1, 3, H, W) in [0, 1] with dynamic H and W
(multiples of 32), outputs `peaks` (1, C, H/4, W/4: sigmoid heat maps with non-maxima zeroed), `size` and
`offset` (1, 2, H/4, W/4). Top-k and box building stay in numpy/torch on the caller's side, shared by both
backends. The class names and whole-frame input size are stored as JSON in metadata_props["safeland"].
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from safeland.dynamic.detect.runners import TorchDetectorRunner, require_detector, trained_input_px
from safeland.errors import SafelandError, missing_extra

OPSET = 17
PARITY_ATOL = 1e-4


def detector_onnx_bytes(model, *, input_px: int = 640, sample_hw: tuple[int, int] = (192, 320),
                        ground: dict | None = None) -> bytes:
    """Serialise the detector to ONNX bytes (dynamic height and width), with its metadata."""
    import warnings

    import torch

    try:
        import onnx
    except ImportError:
        raise missing_extra("onnx", "onnx") from None
    from safeland.models.centernet import DetectionExport

    wrapper = DetectionExport(model.float().eval()).eval()
    image = torch.rand(1, 3, *sample_hw, generator=torch.Generator().manual_seed(0))
    names = ["peaks", "size", "offset"]
    dyn = {"image": {2: "height", 3: "width"}, **{n: {2: "h4", 3: "w4"} for n in names}}
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # tracer warnings about Python-side shape arithmetic
        torch.onnx.export(wrapper, (image,), buf, input_names=["image"], output_names=names, dynamic_axes=dyn,
                          opset_version=OPSET, dynamo=False, do_constant_folding=True)
    proto = onnx.load_from_string(buf.getvalue())
    entry = proto.metadata_props.add()
    entry.key = "safeland"
    entry.value = json.dumps({"format": "safeland-onnx", "version": 1, "spec": model.spec,
                              "output_kind": "detections", "classes": list(model.classes), "input_px": int(input_px),
                              "ground": ground})
    return proto.SerializeToString()


class OnnxDetectorRunner:
    """Runs an exported detector with onnxruntime on the CPU: image (1, 3, H, W) -> (peaks, size, offset)[0]."""

    def __init__(self, source: str | os.PathLike | bytes, threads: int | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError:
            raise missing_extra("onnxruntime", "onnx") from None
        from safeland.models.onnx import session_options

        opts = session_options(ort, threads)
        label = "the in-memory export"
        if not isinstance(source, (bytes, bytearray)):
            label = str(source)
            p = Path(source)
            if not p.is_file():
                raise SafelandError(f"{p}: no such ONNX file; export one from a detector checkpoint with `safeland export`")
            source = p.read_bytes()
        try:
            self.session = ort.InferenceSession(bytes(source), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            raise SafelandError(f"{label}: the ONNX model cannot be loaded ({exc.__class__.__name__}); is the file "
                                "corrupt?") from None
        meta = self.session.get_modelmeta().custom_metadata_map.get("safeland")
        self.metadata = json.loads(meta) if meta else {}
        if self.metadata.get("output_kind") != "detections":
            raise SafelandError(f"{label}: this ONNX file is not a safeland detector (it holds a safety model?); "
                                "export a detector checkpoint")

    def __call__(self, image: np.ndarray):  # noqa: D102
        peaks, size, offset = self.session.run(["peaks", "size", "offset"],
                                               {"image": np.ascontiguousarray(image, dtype=np.float32)})
        return peaks[0], size[0], offset[0]


def check_detector_parity(model, data: bytes, hw_list=((192, 320), (256, 224))) -> dict:
    """Compare PyTorch and onnxruntime outputs on random inputs of several sizes.

    Size and offset maps must agree within `PARITY_ATOL`, and so must the heat at cells that both call a peak.
    Where two neighbouring heat values tie within float rounding, one backend may keep a peak the other drops
    (the 3x3 max-pool's equality test); such cells are counted (`peak_mismatch`) and must stay under 1 % (an
    untrained model, whose heat is nearly flat, has ~0.2 %).
    """
    import torch

    torch_runner, onnx_runner = TorchDetectorRunner(model), OnnxDetectorRunner(data)
    g = torch.Generator().manual_seed(2)
    worst, mismatch, cells = 0.0, 0, 0
    for h, w in hw_list:
        image = torch.rand(1, 3, h, w, generator=g).numpy()
        (p_t, s_t, o_t), (p_o, s_o, o_o) = torch_runner(image), onnx_runner(image)
        both = (p_t > 0) & (p_o > 0)
        mismatch += int(((p_t > 0) != (p_o > 0)).sum())
        cells += p_t.size
        worst = max(worst, float(np.abs(s_t - s_o).max()), float(np.abs(o_t - o_o).max()),
                    float(np.abs(p_t - p_o)[both].max(initial=0.0)))
    return {"max_abs_diff": worst, "peak_mismatch": mismatch,
            "ok": worst <= PARITY_ATOL and mismatch <= 0.01 * cells}


def cached_detector_runner(checkpoint: str | os.PathLike, threads: int | None = None) -> OnnxDetectorRunner:
    """An onnxruntime runner for a detector checkpoint file, exported once and then read from the cache that
    the safety models use (`safeland.models.onnx.cached_export`); its classes and input size are in the metadata."""
    from safeland.models.onnx import cached_export

    path = Path(checkpoint)

    def build(check: bool) -> bytes:
        from safeland.models import load_model

        net, ckpt = load_model(path, return_checkpoint=True)
        require_detector(net, ckpt)
        data = detector_onnx_bytes(net, input_px=trained_input_px(ckpt), ground=(ckpt.get("extra") or {}).get("ground"))
        if check:
            report = check_detector_parity(net, data)
            if not report["ok"]:
                raise SafelandError(f"the ONNX export of {path} disagrees with PyTorch ({report}); use backend torch")
        return data

    return cached_export(path, "detector", build, lambda data: OnnxDetectorRunner(data, threads=threads))


def export_detector_onnx(model, path: str | os.PathLike, *, input_px: int = 640, check: bool = True,
                         ground: dict | None = None) -> dict:
    """Write the detector as ONNX (atomically) after checking parity with PyTorch; returns the report.
    `ground`: the checkpoint's ground record (`extra["ground"]`), kept in the file's metadata."""
    data = detector_onnx_bytes(model, input_px=input_px, ground=ground)
    from safeland.models.onnx import write_checked_onnx

    report = check_detector_parity(model, data) if check else {"ok": True}
    return write_checked_onnx(data, report, path)
