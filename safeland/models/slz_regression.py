"""SLZ regression U-Net (thesis Ch. 3): image -> continuous safety score in [0, 1].

A U-Net on an ImageNet encoder (thesis: MobileNetV2, skips from blocks 13, 6, 3, 1 and the input image; here
by default EfficientNet-Lite0, skips from its stride-16, 8, 4 and 2 stages and the input image). The decoder
is 3x3 conv blocks up to full resolution; a 1x1 conv and a sigmoid give the score. Trained with MAE or MSE on
the 3-grade scale (0 unsafe, 0.5 moderately safe, 1 safe), optionally with the Gaussian margin.
"""

from __future__ import annotations

import torch
from torch import nn

from safeland.errors import SafelandError
from safeland.models.encoders import build_encoder
from safeland.models.layers import ConvBNReLU, SafetyModel, UNetDecoder, check_mode, upsample_to


class SLZRegression(SafetyModel):
    """Regression U-Net.

    Args:
        encoder: "lite0", "plain" or "smp:<name>" (e.g. "smp:mobilenet_v2", needs the smp extra).
        pretrained: ImageNet weights for the encoder.
        decoder_channels: widths of the 4 up blocks (strides 16, 8, 4, 2); the full-resolution block that
            joins the input image has `decoder_channels[-1]` channels too.
        mode: only "rgb" (the thesis model is image-only).

    forward(image, dfi=None) -> {"score": (B, 1, H, W) in [0, 1]}.
    """

    name = "slz-regression"
    output_kind = "score"
    levels = 5

    def __init__(self, encoder: str = "lite0", pretrained: bool = True,
                 decoder_channels: tuple[int, ...] = (64, 48, 32, 24), mode: str = "rgb") -> None:
        super().__init__()
        self._set_spec(dict(encoder=encoder, pretrained=pretrained, decoder_channels=decoder_channels, mode=mode))
        if check_mode(mode) != "rgb":
            raise SafelandError("slz-regression supports only mode 'rgb' (thesis Ch. 3)")
        self.encoder = build_encoder(encoder, pretrained=pretrained)
        self.decoder = UNetDecoder(self.encoder.out_channels, tuple(decoder_channels)[:4])
        c = self.decoder.out_channels
        self.full = ConvBNReLU(c + 3, c)  # the skip from the input image
        self.head = nn.Conv2d(c, 1, 1)
        self._init_normalization(self.encoder.normalization)

    def forward(self, image: torch.Tensor, dfi: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """See the class docstring."""
        img_n, _ = self._prepare(image, None)
        x = self.decoder(self.encoder(img_n))
        x = self.full(torch.cat([upsample_to(x, img_n), img_n], dim=1))
        return {"score": torch.sigmoid(self.head(x))}
