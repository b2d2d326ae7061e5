"""What runs the CenterNet detector on one padded frame, for `Detector` and its ONNX export: the PyTorch runner,
the decoding of the runner's arrays into boxes, and the checks of a detector checkpoint."""

from __future__ import annotations

import numpy as np

from safeland.dynamic.detect.base import DEFAULT_INPUT_PX
from safeland.errors import SafelandError
from safeland.machine import cap_threads


def require_detector(net, ckpt: dict) -> None:
    """Refuse a checkpoint that holds a safety model or a forecaster, naming its file."""
    if getattr(net, "output_kind", None) != "detections":
        raise SafelandError(f"{ckpt['path']}: holds a '{ckpt['spec']['name']}' model, not a detector; pass a "
                            "detector checkpoint (safeland train with task: detect)")


def trained_input_px(ckpt: dict) -> int:
    """The whole-frame size a detector checkpoint was trained for (its config's data.full_frame_px)."""
    data = (ckpt.get("config") or {}).get("data") or {}
    return int(data.get("full_frame_px") or DEFAULT_INPUT_PX)


class TorchDetectorRunner:
    """Runs a `CenterNetDetector` with PyTorch; returns the same arrays as the ONNX graph."""

    def __init__(self, model, threads: int | None = None) -> None:
        import torch

        if threads:
            torch.set_num_threads(cap_threads(int(threads)))
        self.model = model.float().eval()

    def __call__(self, image: np.ndarray):  # noqa: D102
        import torch

        from safeland.models.centernet import peaks

        with torch.inference_mode():
            out = self.model(torch.from_numpy(image))
            return peaks(out["heat"])[0].numpy(), out["size"][0].numpy(), out["offset"][0].numpy()


def decode_numpy(peak_map: np.ndarray, size: np.ndarray, offset: np.ndarray, *, conf: float, max_det: int):
    """`safeland.models.centernet.decode_peaks` on numpy arrays (the ONNX runner's outputs)."""
    import torch

    from safeland.models.centernet import decode_peaks

    boxes, scores, cids = decode_peaks(torch.from_numpy(np.asarray(peak_map)), torch.from_numpy(np.asarray(size)),
                                       torch.from_numpy(np.asarray(offset)), conf=conf, max_det=max_det)
    return boxes.numpy(), scores.numpy(), cids.numpy()
