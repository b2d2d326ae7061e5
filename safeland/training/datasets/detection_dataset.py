"""Training samples for the CenterNet detector: random scale, crop and flips, with dense CenterNet targets.

Each item is a fixed-size crop, so batches stack and the ordinary training loop (`safeland.training.train`) runs
unchanged. Scale augmentation covers both ways the detector sees an image at run time: the whole frame
resized to the detector's input size (`full_frame_px` on its long side), and native-resolution slices
(SAHI-style sliced inference). Crops are centred on an object most of the time, since objects cover a small
part of an aerial frame.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from safeland.errors import SafelandError
from safeland.training.datasets.detection import DetectionSample
from safeland.models.centernet import STRIDE

SIGMA_ALPHA = 0.54  # TTFNet's Gaussian: sigma = alpha * box side / 6 (in heat-map cells)


def draw_targets(boxes: np.ndarray, class_ids: np.ndarray, size_px: tuple[int, int], n_classes: int,
                 max_objects: int = 128, stride: int = STRIDE) -> dict[str, np.ndarray]:
    """CenterNet targets for boxes (xyxy, pixels) in an image of `size_px` (h, w), a multiple of `stride`."""
    h, w = size_px[0] // stride, size_px[1] // stride
    heat = np.zeros((n_classes, h, w), np.float32)
    index = np.zeros(max_objects, np.int64)
    size = np.zeros((max_objects, 2), np.float32)
    offset = np.zeros((max_objects, 2), np.float32)
    mask = np.zeros(max_objects, np.float32)
    order = np.argsort(-(boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])) if len(boxes) else []
    yy, xx = np.arange(h, dtype=np.float32)[:, None], np.arange(w, dtype=np.float32)[None, :]
    for k, j in enumerate(order[:max_objects]):
        x1, y1, x2, y2 = boxes[j] / stride
        bw, bh = max(x2 - x1, 1e-3), max(y2 - y1, 1e-3)
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        ix, iy = min(int(cx), w - 1), min(int(cy), h - 1)
        sx, sy = max(SIGMA_ALPHA * bw / 6, 0.5), max(SIGMA_ALPHA * bh / 6, 0.5)
        r_x, r_y = int(math.ceil(3 * sx)), int(math.ceil(3 * sy))
        ys, xs = slice(max(iy - r_y, 0), min(iy + r_y + 1, h)), slice(max(ix - r_x, 0), min(ix + r_x + 1, w))
        g = np.exp(-((xx[:, xs] - ix) ** 2) / (2 * sx * sx) - ((yy[ys] - iy) ** 2) / (2 * sy * sy))
        c = int(class_ids[j])
        np.maximum(heat[c, ys, xs], g, out=heat[c, ys, xs])
        heat[c, iy, ix] = 1.0
        index[k] = iy * w + ix
        size[k] = (math.log(bw), math.log(bh))
        offset[k] = (cx - ix, cy - iy)
        mask[k] = 1.0
    return {"heat": heat, "index": index, "size": size, "offset": offset, "mask": mask}


class DetectionTrainSet(torch.utils.data.Dataset):
    """Augmented fixed-size crops of detection samples with CenterNet targets.

    Args:
        samples: `DetectionSample`s (boxes in pixels of the stored image).
        n_classes: number of detector classes.
        crop_px: side of the square training crop (a multiple of 32).
        full_frame_px: the detector's whole-frame input size (long side): half of the crops see the image at
            about that scale, the other half at native resolution (as slices see it), each with +-25 % jitter.
        vflip: also flip vertically and rotate by 90 degrees (nadir views; off for oblique ones, whose
            horizon is up).
        augment: False gives a deterministic centre crop at full-frame scale (no flips, no colour changes).
        seed: base of the per-(epoch, item) random streams.
        gsd_m: the samples' ground resolution (metres per pixel), and `ground_band_m` (finest, coarsest): with
            both, each augmented crop is resampled to a ground resolution drawn log-uniformly from the band
            instead of the full-frame / native rule, so that people and cars appear at their physical sizes for
            every resolution the detector is meant to work at (docs/ground_scale.md).
    """

    def __init__(self, samples: list[DetectionSample], n_classes: int, *, crop_px: int = 384,
                 full_frame_px: int = 640, vflip: bool = True, augment: bool = True, max_objects: int = 128,
                 seed: int = 0, gsd_m: float | None = None, ground_band_m: tuple[float, float] | None = None) -> None:
        self.samples = list(samples)
        self.n_classes = int(n_classes)
        self.crop_px, self.full_frame_px = int(crop_px), int(full_frame_px)
        self.vflip, self.augment, self.max_objects = bool(vflip), bool(augment), int(max_objects)
        self.seed, self.epoch = int(seed), 0
        if ground_band_m is not None:
            from safeland.types import check_gsd

            lo, hi = (check_gsd("ground_band_m", v) for v in ground_band_m)
            if lo > hi:
                raise SafelandError(f"ground_band_m must be (finest, coarsest), got {ground_band_m!r}")
            ground_band_m = (lo, hi)
        self.gsd_m, self.ground_band_m = gsd_m, ground_band_m

    def set_epoch(self, epoch: int) -> None:  # noqa: D102 - called by the training loop
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        from safeland.io import read_image

        s = self.samples[i]
        rng = np.random.default_rng([self.seed, self.epoch, i])
        rgb = read_image(s.image_path)
        boxes, cids = s.boxes.astype(np.float32).copy(), s.class_ids.copy()
        h, w = rgb.shape[:2]
        scale = self.full_frame_px / max(h, w)
        if self.augment and self.gsd_m and self.ground_band_m:
            lo, hi = self.ground_band_m
            # never more than 4x larger or 8x smaller: memory, and no detail to gain beyond that
            scale = min(max(self.gsd_m / math.exp(rng.uniform(math.log(lo), math.log(hi))), 1 / 8), 4.0)
        elif self.augment:
            base = scale if rng.random() < 0.5 else 1.0
            scale = base * math.exp(rng.uniform(math.log(0.8), math.log(1.25)))
        rgb = cv2.resize(rgb, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA
                         if scale < 1 else cv2.INTER_LINEAR)
        boxes *= np.float32(rgb.shape[1] / w)
        rgb, boxes, cids = self._crop(rgb, boxes, cids, rng)
        if self.augment:
            rgb, boxes = self._flip(rgb, boxes, rng)
            gain, bias = rng.uniform(0.75, 1.25), rng.uniform(-20, 20)
            rgb = np.clip(rgb.astype(np.float32) * gain + bias, 0, 255).astype(np.uint8)
        targets = draw_targets(boxes, cids, (self.crop_px, self.crop_px), self.n_classes, self.max_objects)
        item = {k: torch.from_numpy(v) for k, v in targets.items()}
        item["image"] = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float() / 255.0
        item["id"] = s.id
        return item

    def _crop(self, rgb, boxes, cids, rng):
        c = self.crop_px
        h, w = rgb.shape[:2]
        if self.augment and len(boxes) and rng.random() < 0.7:  # centre the crop near a random object
            b = boxes[rng.integers(len(boxes))]
            cx, cy = (b[0] + b[2]) / 2 + rng.uniform(-0.4, 0.4) * c, (b[1] + b[3]) / 2 + rng.uniform(-0.4, 0.4) * c
            x0, y0 = int(round(cx - c / 2)), int(round(cy - c / 2))
        elif self.augment:
            x0, y0 = int(rng.integers(min(0, w - c), max(0, w - c) + 1)), int(rng.integers(min(0, h - c), max(0, h - c) + 1))
        else:
            x0, y0 = (w - c) // 2, (h - c) // 2
        x0, y0 = min(max(x0, min(0, w - c)), max(0, w - c)), min(max(y0, min(0, h - c)), max(0, h - c))
        out = np.zeros((c, c, 3), np.uint8)
        sx0, sy0 = max(x0, 0), max(y0, 0)
        sx1, sy1 = min(x0 + c, w), min(y0 + c, h)
        out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = rgb[sy0:sy1, sx0:sx1]
        if not len(boxes):
            return out, boxes, cids
        shifted = boxes - np.float32([x0, y0, x0, y0])
        clipped = np.clip(shifted, 0, c)
        area = (shifted[:, 2] - shifted[:, 0]) * (shifted[:, 3] - shifted[:, 1])
        kept_area = (clipped[:, 2] - clipped[:, 0]) * (clipped[:, 3] - clipped[:, 1])
        keep = (kept_area >= 0.4 * np.maximum(area, 1e-6)) & (clipped[:, 2] - clipped[:, 0] >= 2) & \
               (clipped[:, 3] - clipped[:, 1] >= 2)
        return out, clipped[keep], cids[keep]

    def _flip(self, rgb, boxes, rng):
        c = self.crop_px
        if rng.random() < 0.5:
            rgb = rgb[:, ::-1]
            boxes = np.stack([c - boxes[:, 2], boxes[:, 1], c - boxes[:, 0], boxes[:, 3]], 1) if len(boxes) else boxes
        if self.vflip and rng.random() < 0.5:
            rgb = rgb[::-1]
            boxes = np.stack([boxes[:, 0], c - boxes[:, 3], boxes[:, 2], c - boxes[:, 1]], 1) if len(boxes) else boxes
        if self.vflip and rng.random() < 0.5:  # transpose = rotation by 90 degrees plus a flip
            rgb = rgb.transpose(1, 0, 2)
            boxes = boxes[:, [1, 0, 3, 2]] if len(boxes) else boxes
        return np.ascontiguousarray(rgb), boxes.astype(np.float32)
