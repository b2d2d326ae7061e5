"""Building blocks shared by the safety models: conv blocks, U-Net decoder, SCAB, the model base class."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from safeland.errors import SafelandError


class ConvBNReLU(nn.Sequential):
    """k x k conv (no bias) -> BatchNorm -> ReLU; 'same' output size for stride 1."""

    def __init__(self, cin: int, cout: int, k: int = 3, dilation: int = 1, groups: int = 1) -> None:
        super().__init__(
            nn.Conv2d(cin, cout, k, padding=dilation * (k // 2), dilation=dilation, groups=groups, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )


class SepConvBNReLU(nn.Sequential):
    """Depthwise k x k conv + pointwise 1x1 conv, each with BN (ReLU at the end).

    About k*k/cout times cheaper than a full k x k conv: how the 7x7 head convs stay affordable on a CPU.
    """

    def __init__(self, cin: int, cout: int, k: int = 3, dilation: int = 1) -> None:
        super().__init__(
            nn.Conv2d(cin, cin, k, padding=dilation * (k // 2), dilation=dilation, groups=cin, bias=False),
            nn.BatchNorm2d(cin),
            nn.Conv2d(cin, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )


def conv_block(cin: int, cout: int, k: int = 3, dilation: int = 1, separable: bool = False) -> nn.Module:
    """A full or depthwise-separable conv-BN-ReLU block."""
    return SepConvBNReLU(cin, cout, k, dilation) if separable else ConvBNReLU(cin, cout, k, dilation)


def upsample_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Bilinear resize of `x` to the spatial size of `ref` (align_corners=False, ONNX-friendly)."""
    return F.interpolate(x, size=ref.shape[-2:], mode="bilinear", align_corners=False)


class UpBlock(nn.Module):
    """U-Net up block: x2 bilinear upsample, concatenate the skip, then `n_convs` 3x3 conv-BN-ReLU
    (depthwise-separable when `separable`)."""

    def __init__(self, cin: int, cskip: int, cout: int, n_convs: int = 1, separable: bool = False) -> None:
        super().__init__()
        layers = [conv_block(cin + cskip, cout, separable=separable)]
        layers += [conv_block(cout, cout, separable=separable) for _ in range(n_convs - 1)]
        self.convs = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:  # noqa: D102
        return self.convs(torch.cat([upsample_to(x, skip), skip], dim=1))


class UNetDecoder(nn.Module):
    """Decoder from the stride-32 features up through the skips, ending at stride 32 / 2**len(channels).

    Args:
        enc_channels: channels of the encoder features at strides 2, 4, 8, 16, 32.
        channels: output width of each up block; 3 blocks end at stride 4, 4 at stride 2.
        bottleneck: 1x1 projection width applied to the stride-32 features first (None = keep).
        n_convs: 3x3 convs per up block.
        separable_last: make the last (highest-resolution, costliest) up block depthwise-separable.

    Input: list of 5 feature maps. Output: (B, channels[-1], H/s, W/s).
    """

    def __init__(self, enc_channels: tuple[int, ...], channels: tuple[int, ...] = (64, 48, 32),
                 bottleneck: int | None = None, n_convs: int = 1, separable_last: bool = False) -> None:
        super().__init__()
        if not 1 <= len(channels) <= 4:
            raise SafelandError(f"decoder channels must list 1 to 4 widths, got {channels}")
        deep = enc_channels[-1]
        self.project = nn.Identity()
        if bottleneck:
            self.project = ConvBNReLU(deep, bottleneck, k=1)
            deep = bottleneck
        blocks = []
        cin = deep
        for i, cout in enumerate(channels):
            sep = separable_last and i == len(channels) - 1
            blocks.append(UpBlock(cin, enc_channels[-2 - i], cout, n_convs, separable=sep))
            cin = cout
        self.blocks = nn.ModuleList(blocks)
        self.out_channels = channels[-1]
        self.out_stride = 32 // 2 ** len(channels)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:  # noqa: D102
        x = self.project(feats[-1])
        for i, block in enumerate(self.blocks):
            x = block(x, feats[-2 - i])
        return x


class SCAB(nn.Module):
    """Spatial-Channel Attention Block (thesis Sec. 4.2.4, Fig. 4.3).

    Channel attention: global average pool -> 1x1 conv MLP (reduction r) -> sigmoid -> multiply.
    Spatial attention on the result: one standard 3x3 conv and two dilated 3x3 convs (rates 2 and 4), each to
    one channel, averaged -> sigmoid -> multiply. Output = spatial-attended features + the block input.
    The spatial convs read a 2-channel summary of the features (mean and max over channels, as in CBAM)
    rather than all C channels: the thesis does not say which, and C -> 1 convs are slow on CPU runtimes
    (they cannot use blocked layouts), which made them ~20% of the model's onnxruntime time.

    Input/Output: float (B, C, H, W), same shape.
    """

    def __init__(self, channels: int, reduction: int = 4, dilations: tuple[int, int] = (2, 4)) -> None:
        super().__init__()
        hidden = max(channels // reduction, 4)
        self.channel_mlp = nn.Sequential(
            nn.Conv2d(channels, hidden, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, channels, 1)
        )
        self.spatial = nn.ModuleList(
            [nn.Conv2d(2, 1, 3, padding=1)] + [nn.Conv2d(2, 1, 3, padding=d, dilation=d) for d in dilations]
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        y = x * torch.sigmoid(self.channel_mlp(x.mean(dim=(2, 3), keepdim=True)))
        summary = torch.cat([y.mean(dim=1, keepdim=True), y.amax(dim=1, keepdim=True)], dim=1)
        att = sum(conv(summary) for conv in self.spatial) / len(self.spatial)
        return y * torch.sigmoid(att) + x


class SafetyModel(nn.Module):
    """Base class: records the spec that rebuilds the model and normalises inputs inside forward.

    Subclasses set `output_kind`, `levels`, `input_mode` and call `_init_normalization`.
    """

    output_kind: str = ""
    levels: int = 5
    input_mode: str = "rgb"
    name: str = ""

    def _set_spec(self, kwargs: dict[str, Any]) -> None:
        self.spec = {"name": self.name, "kwargs": _plain(kwargs)}

    def _init_normalization(self, rgb_norm: dict, dfi_norm: dict | None = None) -> None:
        # Non-persistent: fixed by the architecture, recorded in the checkpoint's "normalization" field.
        self.normalization = {"image": rgb_norm, "dfi": dfi_norm}
        self.register_buffer("_rgb_mean", torch.tensor(rgb_norm["mean"]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_rgb_std", torch.tensor(rgb_norm["std"]).view(1, 3, 1, 1), persistent=False)
        d = dfi_norm or {"mean": [0.5] * 3, "std": [0.5] * 3}
        self.register_buffer("_dfi_mean", torch.tensor(d["mean"]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_dfi_std", torch.tensor(d["std"]).view(1, 3, 1, 1), persistent=False)

    def set_normalization(self, normalization: dict) -> None:
        """Use the input normalisation recorded in a checkpoint ({"image": {"mean", "std"}, "dfi": ...})."""
        for key, prefix in (("image", "_rgb"), ("dfi", "_dfi")):
            norm = (normalization or {}).get(key)
            if norm:
                getattr(self, f"{prefix}_mean").copy_(torch.tensor(norm["mean"]).view(1, 3, 1, 1))
                getattr(self, f"{prefix}_std").copy_(torch.tensor(norm["std"]).view(1, 3, 1, 1))
        self.normalization = {"image": (normalization or {}).get("image") or self.normalization["image"],
                              "dfi": (normalization or {}).get("dfi") or self.normalization["dfi"]}

    def _prepare(self, image: torch.Tensor | None, dfi: torch.Tensor | None):
        """Check shapes and normalise; returns (image_n or None, dfi_n or None)."""
        ref = image if image is not None else dfi
        if ref is None or ref.dim() != 4 or ref.shape[1] != 3:
            raise SafelandError("model input must be a float tensor (B, 3, H, W) in [0, 1]")
        h, w = int(ref.shape[-2]), int(ref.shape[-1])
        if h % 32 or w % 32:
            raise SafelandError(f"model input size {h}x{w} must be a multiple of 32; pad or resize the image")
        img_n = dfi_n = None
        if self.input_mode in ("rgb", "fusion"):
            if image is None:
                raise SafelandError(f"model input mode '{self.input_mode}' needs the RGB image")
            img_n = (image - self._rgb_mean) / self._rgb_std
        if self.input_mode in ("dfi", "fusion"):
            if dfi is None:
                raise SafelandError(f"model input mode '{self.input_mode}' needs the DFI (depth, flatness, "
                                    "inclination) tensor; pass dfi= or use an rgb-mode model")
            if dfi.shape != ref.shape:
                raise SafelandError(f"dfi shape {tuple(dfi.shape)} must equal the image shape {tuple(ref.shape)}")
            dfi_n = (dfi - self._dfi_mean) / self._dfi_std
        return img_n, dfi_n

    def _branch_features(self, image: torch.Tensor | None, dfi: torch.Tensor | None) -> torch.Tensor:
        """Run the RGB and/or DFI encoder-decoder branches the input mode uses; concatenate their features."""
        img_n, dfi_n = self._prepare(image, dfi)
        parts = []
        if img_n is not None:
            parts.append(self.rgb_decoder(self.rgb_encoder(img_n)))
        if dfi_n is not None:
            parts.append(self.dfi_decoder(self.dfi_encoder(dfi_n)))
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)


def _plain(obj: Any) -> Any:
    """Convert tuples to lists recursively so the spec survives JSON/YAML and torch weights_only loading."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def check_mode(mode: str) -> str:
    """Validate an input mode name."""
    if mode not in ("rgb", "dfi", "fusion"):
        raise SafelandError(f"mode must be 'rgb', 'dfi' or 'fusion', got {mode!r}")
    return mode
