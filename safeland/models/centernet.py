"""An anchor-free object detector (CenterNet, Zhou et al. 2019) on the EfficientNet-Lite0 features.

Structure: the Lite0 encoder's features at strides 4, 8, 16 and 32 are merged top-down (an FPN: 1x1 laterals,
x2 upsampling, sums) into one `neck_channels` map at stride 4, followed by three small heads:
- `heat`: one logit map per class; an object is a Gaussian peak at its box centre;
- `size`: log(box width / stride), log(box height / stride) at the centre;
- `offset`: the sub-cell position of the centre (0..1 in x and y).
Decoding keeps the local maxima of the class heat maps (a 3x3 max-pool, CenterNet's NMS), the `max_det` best,
and builds each box from its cell, offset and size. Any input size that is a multiple of 32 works; the
`safeland.dynamic.detect.Detector` pads other sizes.

Why stride 4: the thesis' hard cases are small people seen from altitude (10-30 px); at stride 4 a 12 px
person still covers 3x3 cells of the heat map.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from safeland.errors import SafelandError
from safeland.models.encoders import build_encoder
from safeland.models.layers import ConvBNReLU, SafetyModel, SepConvBNReLU

STRIDE = 4
HEAT_PRIOR = 0.05  # initial object probability of every heat-map cell (focal-loss bias init)


class _Head(nn.Sequential):
    def __init__(self, cin: int, mid: int, cout: int, bias: float = 0.0) -> None:
        super().__init__(SepConvBNReLU(cin, mid, 3), nn.Conv2d(mid, cout, 1))
        nn.init.constant_(self[-1].bias, bias)


class CenterNetDetector(SafetyModel):
    """CenterNet detector.

    Args:
        classes: class names, in output order (default `safeland.dynamic.detect.CLASSES`).
        encoder: "lite0" (ImageNet EfficientNet-Lite0), "plain" or "smp:<name>".
        pretrained: load the encoder's ImageNet weights (lite0: from the installed package file).
        neck_channels: width of the merged stride-4 feature map.
        head_channels: width of each head's hidden layer.

    forward(image): float (B, 3, H, W) in [0, 1], H and W multiples of 32. Returns {"heat": logits (B, C, H/4,
    W/4), "size": (B, 2, H/4, W/4), "offset": (B, 2, H/4, W/4)}.
    """

    name = "centernet"
    output_kind = "detections"
    levels = 0  # not a safety model: no ranks
    input_mode = "rgb"
    stride = STRIDE

    def __init__(self, classes: tuple[str, ...] | list[str] | None = None, encoder: str = "lite0",
                 pretrained: bool = True, neck_channels: int = 64, head_channels: int = 64) -> None:
        super().__init__()
        from safeland.labels.agents import CLASSES

        classes = tuple(str(c) for c in (classes or CLASSES))
        if not classes or len(set(classes)) != len(classes):
            raise SafelandError(f"classes must be a non-empty list of distinct names, got {list(classes)}")
        self._set_spec(dict(classes=classes, encoder=encoder, pretrained=pretrained, neck_channels=neck_channels,
                            head_channels=head_channels))
        self.classes = classes
        self.encoder = build_encoder(encoder, pretrained=pretrained)
        self._init_normalization(self.encoder.normalization)
        chans = self.encoder.out_channels[1:]  # strides 4, 8, 16, 32
        self.laterals = nn.ModuleList(ConvBNReLU(c, neck_channels, k=1) for c in chans)
        self.smooth = SepConvBNReLU(neck_channels, neck_channels, 3)
        self.heat = _Head(neck_channels, head_channels, len(classes), bias=-math.log((1 - HEAT_PRIOR) / HEAT_PRIOR))
        self.size = _Head(neck_channels, head_channels, 2)
        self.offset = _Head(neck_channels, head_channels, 2)

    def forward(self, image: torch.Tensor, dfi: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """See the class docstring (`dfi` is accepted for the training loop's call and ignored)."""
        x, _ = self._prepare(image, None)
        feats = self.encoder(x)[1:]
        p = self.laterals[-1](feats[-1])
        for lateral, f in zip(reversed(self.laterals[:-1]), reversed(feats[:-1])):
            p = lateral(f) + F.interpolate(p, size=f.shape[-2:], mode="nearest")
        p = self.smooth(p)
        return {"heat": self.heat(p), "size": self.size(p), "offset": self.offset(p)}


class DetectionExport(nn.Module):
    """What ONNX holds: heat-map peaks (sigmoid, non-maxima zeroed), size and offset maps."""

    def __init__(self, model: CenterNetDetector) -> None:
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor):  # noqa: D102
        out = self.model(image)
        return peaks(out["heat"]), out["size"], out["offset"]


def peaks(heat_logits: torch.Tensor) -> torch.Tensor:
    """Sigmoid heat map with every value that is not the maximum of its 3x3 neighbourhood set to 0."""
    heat = torch.sigmoid(heat_logits)
    return heat * (F.max_pool2d(heat, 3, stride=1, padding=1) == heat).to(heat.dtype)


def decode_peaks(peak_map: torch.Tensor, size: torch.Tensor, offset: torch.Tensor, *, conf: float = 0.25,
                 max_det: int = 300, stride: int = STRIDE):
    """Boxes of one image from its peak map (C, h, w), size and offset maps (2, h, w).

    Returns (boxes float32 (N, 4) xyxy in input pixels, scores (N,), class ids int64 (N,)), best first.
    """
    c, h, w = peak_map.shape
    flat = peak_map.reshape(-1)
    k = min(int(max_det), flat.numel())
    scores, idx = torch.topk(flat, k)
    keep = scores >= conf
    scores, idx = scores[keep], idx[keep]
    cls = idx // (h * w)
    cell = idx % (h * w)
    ys, xs = (cell // w).float(), (cell % w).float()
    ox, oy = offset[0].reshape(-1)[cell], offset[1].reshape(-1)[cell]
    bw = torch.exp(size[0].reshape(-1)[cell].clamp(max=8.0)) * stride
    bh = torch.exp(size[1].reshape(-1)[cell].clamp(max=8.0)) * stride
    cx, cy = (xs + ox) * stride, (ys + oy) * stride
    boxes = torch.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], dim=1)
    return boxes.float(), scores.float(), cls.long()


class CenterNetLoss(nn.Module):
    """CenterNet's loss: penalty-reduced focal loss on the heat maps + L1 on log size and offset at centres.

    Targets (from `safeland.training.datasets.detection_dataset.DetectionTrainSet`): "heat" (B, C, h, w) Gaussian peaks in [0, 1],
    "index" (B, K) flat cell index of each object's centre, "size" (B, K, 2) log(w/stride), log(h/stride),
    "offset" (B, K, 2), "mask" (B, K) 1 for real objects, 0 for padding.

    Args:
        size_weight, offset_weight: weights of the two regression terms (the heat term has weight 1).
        alpha, beta: the focal loss' exponents (CenterNet: 2 and 4).
    """

    def __init__(self, size_weight: float = 1.0, offset_weight: float = 1.0, alpha: float = 2.0,
                 beta: float = 4.0) -> None:
        super().__init__()
        for name, value in (("size_weight", size_weight), ("offset_weight", offset_weight), ("alpha", alpha),
                            ("beta", beta)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise SafelandError(f"loss {name} must be a non-negative number, got {value!r}")
        self.size_weight, self.offset_weight = float(size_weight), float(offset_weight)
        self.alpha, self.beta = float(alpha), float(beta)

    def forward(self, outputs: dict, batch: dict):  # noqa: D102
        logits, target = outputs["heat"].float(), batch["heat"].float()
        pred = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
        pos = target.eq(1).float()
        log_p, log_1p = F.logsigmoid(logits).clamp(min=math.log(1e-4)), F.logsigmoid(-logits).clamp(min=math.log(1e-4))
        pos_loss = -(log_p * (1 - pred) ** self.alpha * pos).sum()
        neg_loss = -(log_1p * pred ** self.alpha * (1 - target) ** self.beta * (1 - pos)).sum()
        n_pos = pos.sum().clamp(min=1.0)
        heat_loss = (pos_loss + neg_loss) / n_pos
        mask = batch["mask"].float()
        n_obj = mask.sum().clamp(min=1.0)
        size_loss = self._l1(outputs["size"], batch["index"], batch["size"], mask) / n_obj
        offset_loss = self._l1(outputs["offset"], batch["index"], batch["offset"], mask) / n_obj
        loss = heat_loss + self.size_weight * size_loss + self.offset_weight * offset_loss
        logs = {"heat": float(heat_loss.detach()), "size": float(size_loss.detach()), "offset": float(offset_loss.detach())}
        return loss, logs

    @staticmethod
    def _l1(pred_map: torch.Tensor, index: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, c = pred_map.shape[:2]
        pred = pred_map.reshape(b, c, -1).gather(2, index[:, None, :].expand(b, c, index.shape[1]))  # (B, 2, K)
        return (F.l1_loss(pred.transpose(1, 2), target, reduction="none").sum(-1) * mask).sum()
