"""OR-SLZNet: deep ordinal regression of 5 safety ranks (thesis Ch. 4.2.2-4.2.5).

Structure (thesis Fig. 4.2), as built here:
- Low level: two parallel sub-U-Nets. Photometric (RGB): an encoder (`rgb_encoder="lite0"`, the ImageNet
  EfficientNet-Lite0, or "plain", the thesis-style from-scratch encoder) whose stride-32 features are projected
  to a `bottleneck`-channel bottleneck, then up blocks with skips. Geometric (DFI): `PlainEncoder` (stem + 4
  conv blocks down to a `dfi_widths[-1]` = 256-channel bottleneck) and 3 up blocks. Branch outputs are
  concatenated (mode "fusion"), or only one branch exists (modes "rgb", "dfi").
- Mid level: parallel dilated 3x3 convs (rates `dilations`, default 1, 2, 4, 8), concatenated, 1x1 fused, plus
  a residual, for context at several object sizes.
- High level: K-1 = 4 sub-task heads. Head k: parallel 3x3 and 7x7 convs -> concat -> SCAB -> 3x3 conv -> 1x1
  conv -> logit of P(Y >= k).

Deviation from the thesis (which ran at 512x512 on a GPU): to run in about 100 ms per 512x512 image on a
2-core CPU, the decoders stop at stride `head_stride` (4 by default: the "transparent" 4th up block and the
full-resolution stages are dropped), the mid level and heads run at that stride, the head convs are
depthwise-separable when `separable=True`, and the 4 logit maps are bilinearly upsampled to the input size.
"""

from __future__ import annotations

import torch
from torch import nn

from safeland.errors import SafelandError
from safeland.models.encoders import build_encoder
from safeland.models.layers import (SCAB, ConvBNReLU, SafetyModel, UNetDecoder, check_mode, conv_block,
                                    upsample_to)


class ContextModule(nn.Module):
    """Mid level: parallel dilated 3x3 convs (depthwise when `separable`), concatenated and fused by a 1x1 conv.

    Input (B, cin, h, w) -> output (B, cout, h, w); a 1x1 projection of the input is added as a residual.
    Depthwise branches leave all channel mixing to the 1x1 fuse (as in a depthwise ASPP), ~2x cheaper.
    """

    def __init__(self, cin: int, cout: int, dilations: tuple[int, ...] = (1, 2, 4, 8),
                 separable: bool = True) -> None:
        super().__init__()
        groups = cin if separable else 1
        self.branches = nn.ModuleList(ConvBNReLU(cin, cin, 3, dilation=int(d), groups=groups) for d in dilations)
        self.fuse = ConvBNReLU(cin * len(dilations), cout, k=1)
        self.skip = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        return self.fuse(torch.cat([b(x) for b in self.branches], dim=1)) + self.skip(x)


class SubTaskHead(nn.Module):
    """High-level pipeline for one sub-task: 3x3 || 7x7 conv -> concat -> SCAB -> 3x3 conv -> 1x1 -> logit.

    Input (B, cin, h, w) -> logit (B, 1, h, w).
    """

    def __init__(self, cin: int, channels: int = 16, separable: bool = True) -> None:
        super().__init__()
        self.conv3 = conv_block(cin, channels, 3, separable=separable)
        self.conv7 = conv_block(cin, channels, 7, separable=separable)
        self.scab = SCAB(2 * channels)
        self.refine = conv_block(2 * channels, channels, 3, separable=separable)
        self.logit = nn.Conv2d(channels, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        y = self.scab(torch.cat([self.conv3(x), self.conv7(x)], dim=1))
        return self.logit(self.refine(y))


class ORSLZNet(SafetyModel):
    """OR-SLZNet ordinal safety model.

    Args:
        mode: "rgb" (image only), "dfi" (depth/flatness/inclination only) or "fusion" (both).
        rgb_encoder: "lite0" (ImageNet EfficientNet-Lite0), "plain" (from scratch, widths `dfi_widths`), or
            "smp:<name>" (needs the smp extra).
        pretrained: load the encoder's ImageNet weights (lite0: from the installed package file).
        bottleneck: width of the RGB bottleneck (1x1 projection of the stride-32 features).
        decoder_channels: widths of the up blocks (stride 16, 8, 4); the first 32/head_stride/2 are used.
        dfi_widths: DFI sub-encoder channels at strides 2..32 (last = bottleneck, thesis 256).
        mid_channels: width of the mid-level features.
        dilations: dilation rates of the context module.
        head_channels: width of each sub-task head.
        head_stride: stride (4 or 8) at which the mid level and heads run.
        separable: depthwise-separable convs in the heads, the context branches and the last up block
            (fast) instead of full convs (thesis).
        levels: number of ranks K (K-1 sub-tasks); 5 in the thesis.

    forward(image, dfi=None): image float (B,3,H,W) in [0,1], dfi float (B,3,H,W) in [0,1] (modes dfi/fusion);
    H, W multiples of 32. Returns {"logits": (B, K-1, H, W)}, logit k-1 predicting 1(Y >= k).
    """

    name = "or-slznet"
    output_kind = "ordinal"

    def __init__(self, mode: str = "rgb", rgb_encoder: str = "lite0", pretrained: bool = True,
                 bottleneck: int = 128, decoder_channels: tuple[int, ...] = (64, 32, 24),
                 dfi_widths: tuple[int, ...] = (16, 32, 64, 128, 256), mid_channels: int = 32,
                 dilations: tuple[int, ...] = (1, 2, 4, 8), head_channels: int = 16, head_stride: int = 4,
                 separable: bool = True, levels: int = 5) -> None:
        super().__init__()
        self._set_spec(dict(mode=mode, rgb_encoder=rgb_encoder, pretrained=pretrained, bottleneck=bottleneck,
                            decoder_channels=decoder_channels, dfi_widths=dfi_widths, mid_channels=mid_channels,
                            dilations=dilations, head_channels=head_channels, head_stride=head_stride,
                            separable=separable, levels=levels))
        self.input_mode = check_mode(mode)
        if head_stride not in (4, 8):
            raise SafelandError(f"head_stride must be 4 or 8, got {head_stride}")
        if levels < 2:
            raise SafelandError(f"levels must be at least 2, got {levels}")
        self.levels = int(levels)
        n_up = {4: 3, 8: 2}[head_stride]
        if len(decoder_channels) < n_up:
            raise SafelandError(f"decoder_channels needs {n_up} widths for head_stride {head_stride}")
        dec = tuple(int(c) for c in decoder_channels[:n_up])
        low = 0
        rgb_norm = {"mean": [0.5] * 3, "std": [0.5] * 3}
        self.rgb_encoder = self.rgb_decoder = self.dfi_encoder = self.dfi_decoder = None
        if mode in ("rgb", "fusion"):
            self.rgb_encoder = build_encoder(rgb_encoder, pretrained=pretrained, widths=tuple(dfi_widths))
            rgb_norm = self.rgb_encoder.normalization
            self.rgb_decoder = UNetDecoder(self.rgb_encoder.out_channels, dec, bottleneck=bottleneck,
                                           separable_last=separable)
            low += dec[-1]
        if mode in ("dfi", "fusion"):
            self.dfi_encoder = build_encoder("plain", widths=tuple(dfi_widths))
            self.dfi_decoder = UNetDecoder(self.dfi_encoder.out_channels, dec, bottleneck=None,
                                           separable_last=separable)
            low += dec[-1]
        self._init_normalization(rgb_norm, {"mean": [0.5] * 3, "std": [0.5] * 3})
        self.context = ContextModule(low, mid_channels, tuple(dilations), separable)
        self.heads = nn.ModuleList(SubTaskHead(mid_channels, head_channels, separable) for _ in range(levels - 1))

    def forward(self, image: torch.Tensor | None, dfi: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """See the class docstring."""
        x = self.context(self._branch_features(image, dfi))
        logits = torch.cat([head(x) for head in self.heads], dim=1)
        ref = image if image is not None else dfi
        return {"logits": upsample_to(logits, ref)}
