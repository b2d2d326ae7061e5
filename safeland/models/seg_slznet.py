"""SEG-SLZNet (thesis Ch. 4.2.6): late-fusion segmentation baseline over the 5 safety ranks.

RGB and DFI each go through a U-Net whose encoder is ImageNet-pretrained and FROZEN (weights fixed,
requires_grad False, BatchNorm kept in eval mode even in train()) and whose decoder is trainable. The DFI
branch uses the same pretrained architecture on the 3 DFI channels, so the pretrained filters stay valid.
The last decoder feature maps are concatenated and a light head (3x3 conv + 1x1 conv) gives 5 logits,
trained with cross-entropy. As in OR-SLZNet, decoders stop at stride `out_stride` (4) and the logits are
bilinearly upsampled, to keep CPU cost comparable.
"""

from __future__ import annotations

import torch
from torch import nn

from safeland.errors import SafelandError
from safeland.models.encoders import build_encoder
from safeland.models.layers import ConvBNReLU, SafetyModel, UNetDecoder, check_mode, upsample_to


class SEGSLZNet(SafetyModel):
    """Late-fusion segmentation model with frozen pretrained encoders.

    Args:
        mode: "rgb", "dfi" or "fusion".
        encoder: "lite0" or "smp:<name>" (the same architecture is used for both branches).
        pretrained: ImageNet weights for the (frozen) encoders.
        decoder_channels: widths of the up blocks (strides 16, 8, 4); output at stride 32/2**len.
        head_channels: width of the segmentation head.
        levels: number of classes (ranks).

    forward(image, dfi=None) -> {"logits": (B, levels, H, W)}.
    """

    name = "seg-slznet"
    output_kind = "classes"

    def __init__(self, mode: str = "fusion", encoder: str = "lite0", pretrained: bool = True,
                 decoder_channels: tuple[int, ...] = (64, 32, 24), head_channels: int = 32,
                 levels: int = 5) -> None:
        super().__init__()
        self._set_spec(dict(mode=mode, encoder=encoder, pretrained=pretrained, decoder_channels=decoder_channels,
                            head_channels=head_channels, levels=levels))
        self.input_mode = check_mode(mode)
        if encoder == "plain":
            raise SafelandError("seg-slznet needs a pretrained encoder ('lite0' or 'smp:<name>'), not 'plain'")
        self.levels = int(levels)
        dec = tuple(int(c) for c in decoder_channels)
        self.rgb_encoder = self.rgb_decoder = self.dfi_encoder = self.dfi_decoder = None
        width = 0
        norm = None
        if mode in ("rgb", "fusion"):
            self.rgb_encoder = build_encoder(encoder, pretrained=pretrained)
            self.rgb_decoder = UNetDecoder(self.rgb_encoder.out_channels, dec)
            norm = self.rgb_encoder.normalization
            width += dec[-1]
        if mode in ("dfi", "fusion"):
            self.dfi_encoder = build_encoder(encoder, pretrained=pretrained)
            self.dfi_decoder = UNetDecoder(self.dfi_encoder.out_channels, dec)
            norm = self.dfi_encoder.normalization
            width += dec[-1]
        # Both branches feed a pretrained encoder, so DFI gets the encoder's normalisation too.
        self._init_normalization(norm, norm)
        for enc in self._encoders():
            for p in enc.parameters():
                p.requires_grad_(False)
            enc.eval()
        self.head = nn.Sequential(ConvBNReLU(width, head_channels), nn.Conv2d(head_channels, levels, 1))

    def _encoders(self) -> list[nn.Module]:
        return [e for e in (self.rgb_encoder, self.dfi_encoder) if e is not None]

    def train(self, mode: bool = True) -> "SEGSLZNet":
        """Switch train/eval, keeping the frozen encoders in eval mode (their BatchNorm statistics fixed)."""
        super().train(mode)
        for enc in self._encoders():
            enc.eval()
        return self

    def forward(self, image: torch.Tensor | None, dfi: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """See the class docstring."""
        logits = self.head(self._branch_features(image, dfi))
        ref = image if image is not None else dfi
        return {"logits": upsample_to(logits, ref)}
