"""The torch `SafetyDataset`: images + safety targets (+ DFI cues), aligned augmentation, haze (Eq. 4.9)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import ConcatDataset, Dataset

from safeland.errors import SafelandError
from safeland.labels import get_label_map, to_ranks, to_scores

# Mid-Air encodes the sky as ~65 km; anything this far is "at infinity" for haze normalisation.
SKY_DEPTH_M = 10_000.0
# Mid-Air: depth_m = 512 / disparity (focal length 512 px x baseline 1 m), as public Mid-Air loaders compute.
MIDAIR_DISPARITY_TO_DEPTH = 512.0


# ---- file decoding -----------------------------------------------------------------------------------

def _read_rgb(path: Path) -> np.ndarray:
    """Photo -> uint8 (H, W, 3) RGB, fast (OpenCV) for gray, RGBA and 16-bit files too."""
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:  # unreadable by OpenCV: safeland.io gives the clear error (or reads exotic formats)
        from safeland.io import read_image
        return read_image(path)
    if arr.dtype == np.uint16:
        top = float(arr.max()) or 1.0
        arr = np.clip(arr.astype(np.float32) * (255.0 / top), 0, 255).astype(np.uint8)
    elif arr.dtype != np.uint8:
        from safeland.io import read_image
        return read_image(path)
    if arr.ndim == 2:
        return cv2.cvtColor(arr, cv2.COLOR_GRAY2RGB)
    if arr.shape[2] == 4:
        return cv2.cvtColor(arr, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)


def _read_mask(path: Path) -> np.ndarray:
    """Label mask as stored: (H, W) ids or (H, W, 3) RGB, like `safeland.io.read_label_image` but decoded
    with OpenCV (about 2x faster than PIL on 1500x1000 colour PNGs). Palette PNGs go through PIL, because
    OpenCV would expand their indices (the class ids) to colours."""
    from PIL import Image

    from safeland.io import read_label_image
    try:
        with Image.open(path) as im:
            mode = im.mode
    except Exception:  # noqa: BLE001 - let safeland.io produce the clear error
        return read_label_image(path)
    if mode not in ("L", "RGB", "RGBA", "I;16", "I;16B", "I;16L"):
        return read_label_image(path)
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:
        return read_label_image(path)
    if arr.ndim == 2:
        return arr
    if arr.shape[2] == 4:
        return cv2.cvtColor(arr, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)


def read_float16_png(path: str | os.PathLike) -> np.ndarray:
    """A 16-bit PNG whose bits are float16 values (Mid-Air depth / disparity) -> float32 (H, W)."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        raise SafelandError(f"{path}: expected a single-channel 16-bit PNG holding float16 values (Mid-Air "
                            "depth/disparity); the file is missing, corrupt or of another kind")
    return raw.view(np.float16).astype(np.float32)


def load_depth_m(sample) -> np.ndarray:
    """Metric depth of a sample, float32 (H, W) in metres; non-finite where unknown.

    Sources, in order: `depth_path` (.npy metres, float TIFF metres, or a float16-bit PNG in metres as
    Mid-Air stores it), then `disparity_path` (Mid-Air float16 disparity; depth = 512 / d).
    """
    if sample.depth_path is not None:
        p = Path(sample.depth_path)
        if p.suffix.lower() == ".npy":
            try:
                depth = np.load(p).astype(np.float32)
            except (OSError, ValueError) as exc:
                raise SafelandError(f"{p}: cannot read the depth array ({exc})") from None
        elif p.suffix.lower() in (".tif", ".tiff"):
            depth = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if depth is None:
                raise SafelandError(f"{p}: cannot read the depth TIFF")
            depth = depth.astype(np.float32)
        else:
            depth = read_float16_png(p)
        if depth.ndim != 2:
            raise SafelandError(f"{p}: a depth map must be single-channel (H, W), got shape {depth.shape}")
        return depth
    if sample.disparity_path is not None:
        disp = read_float16_png(sample.disparity_path)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(disp > 0, MIDAIR_DISPARITY_TO_DEPTH / disp, np.inf).astype(np.float32)
        return depth
    raise SafelandError(f"{sample.image_path}: the {sample.dataset or 'dataset'} sample has no depth or disparity; "
                        "DFI cues and haze need depth (use a dataset with depth, e.g. Mid-Air)")


# ---- haze (Eq. 4.9) -----------------------------------------------------------------------------------

def apply_haze(image: np.ndarray, depth: np.ndarray, beta: float = 2.0, airlight: float = 1.0) -> np.ndarray:
    """Atmospheric scattering model of Eq. 4.9: I = J*T + A*(1 - T), T = exp(-beta * D).

    Args:
        image: J, float (H, W, 3) in [0, 1] or uint8 (H, W, 3) (divided by 255).
        depth: (H, W) depth in any unit; normalised to D in [0, 1] by the min and max of its finite
            values; non-finite pixels (sky at infinity) get D = 1. A constant depth gives D = 0 (no haze).
        beta: scattering coefficient (thesis: 2).
        airlight: A, the atmospheric light, same for the three channels (thesis: 1 = white).

    Returns:
        float32 (H, W, 3) in [0, 1].

    Raises:
        SafelandError: depth missing or of another size than the image.
    """
    if depth is None:
        raise SafelandError("haze needs a depth map (Eq. 4.9 uses T = exp(-beta * depth)); this sample has none")
    img = np.asarray(image)
    img = img.astype(np.float32) / 255.0 if img.dtype == np.uint8 else img.astype(np.float32)
    d = np.asarray(depth, dtype=np.float32)
    if d.shape != img.shape[:2]:
        raise SafelandError(f"haze: depth shape {d.shape} differs from image shape {img.shape[:2]}")
    finite = np.isfinite(d)
    D = np.ones_like(d)
    if finite.any():
        lo, hi = float(d[finite].min()), float(d[finite].max())
        D[finite] = (d[finite] - lo) / (hi - lo) if hi > lo else 0.0
    T = np.exp(-float(beta) * D)[..., None]
    return np.clip(img * T + float(airlight) * (1.0 - T), 0.0, 1.0).astype(np.float32)


# ---- the dataset ----------------------------------------------------------------------------------------

def _size(value, what: str) -> tuple[int, int] | None:
    """int n -> (n, n); (h, w) -> (h, w); None -> None."""
    if value is None:
        return None
    if isinstance(value, (int, np.integer)):
        value = (int(value), int(value))
    if len(value) != 2 or any(int(v) <= 0 for v in value):
        raise SafelandError(f"{what} must be a positive int or (height, width) in pixels, got {value!r}")
    return int(value[0]), int(value[1])


class SafetyDataset(Dataset):
    """Images with safety targets for training and evaluation.

    Args:
        samples: `Sample`s from a reader (e.g. `reader.samples("train")`).
        label_map: LabelMap, built-in name or map file for the masks.
        levels: 5 (ranks 0..4) or 3 (grades 0..2) for target="ranks".
        target: "ranks" -> item["ranks"] int64 (H, W), 255 = ignored; "scores" -> item["scores"] float32
            (H, W) in [0, 1] and item["valid"] bool (H, W) (False = ignored, exclude from the loss); "both" ->
            all three from one read of the image and mask (evaluation of score models).
        with_dfi: add item["dfi"] float32 (3, H, W) (depth, flatness, inclination from `safeland.static.cues.dfi`);
            needs depth in every sample.
        crop_px: int or (h, w): random crop when augmenting, centre crop otherwise (after resizing).
        resize_px: int or (h, w): resize everything first (images area/linear, labels nearest).
        augment: random flips, 90-degree rotations (square outputs; 180 degrees otherwise), random crops,
            brightness/contrast jitter on the image only; labels and cues follow every geometric change.
        haze_fraction: this fraction of the items (a fixed, seeded subset) is hazed with `apply_haze`.
        margin_px: Ch. 4 band (pixels of the original mask) around very unsafe pixels set to unsafe.
        margin_sigma_px: Ch. 3 Gaussian margin (pixels of the original mask) for target="scores".
        seed: seed of augmentation and of the hazed subset; items are deterministic given (seed, epoch, index).
        ground_scale: (lo, hi), with `augment`: after resizing, each item is rescaled by a factor drawn
            log-uniformly from [lo, hi] (0.25 = a quarter of the pixels per metre, as from 4x the altitude or
            an ~8 cm/px orthophoto for 2 cm/px photos; 2 = twice as close), then cropped to `crop_px`, which it
            needs. Where a shrunk image is smaller than the crop it is padded: the image by reflection, every
            target as ignored (rank 255, valid False), so no label is invented. None = native scale only.

    Items are dicts: "image" float32 (3, H, W) in [0, 1] (not normalised), the target(s), optionally "dfi",
    "hazed" (bool) and "id" (str).
    """

    def __init__(self, samples: Sequence, label_map, levels: int = 5, target: str = "ranks",
                 with_dfi: bool = False, crop_px=None, resize_px=None, augment: bool = False,
                 haze_fraction: float = 0.0, margin_px: float = 0, seed: int = 0,
                 margin_sigma_px: float = 0, ground_scale=None) -> None:
        self.samples = list(samples)
        if not self.samples:
            raise SafelandError("SafetyDataset got no samples; check the dataset root and split")
        self.label_map = get_label_map(label_map)
        if levels not in (3, 5):
            raise SafelandError(f"levels must be 5 or 3, got {levels!r}")
        if target not in ("ranks", "scores", "both"):
            raise SafelandError(f"target must be 'ranks', 'scores' or 'both', got {target!r}")
        if not (0.0 <= float(haze_fraction) <= 1.0):
            raise SafelandError(f"haze_fraction must be in [0, 1], got {haze_fraction!r}")
        self.levels, self.target, self.with_dfi = levels, target, bool(with_dfi)
        self.crop_px, self.resize_px = _size(crop_px, "crop_px"), _size(resize_px, "resize_px")
        self.augment, self.haze_fraction = bool(augment), float(haze_fraction)
        self.margin_px, self.margin_sigma_px, self.seed = margin_px, margin_sigma_px, int(seed)
        self.epoch = 0
        self.ground_scale = check_ground_scale(ground_scale)
        if self.ground_scale is not None and self.augment and self.crop_px is None:
            raise SafelandError("ground_scale augmentation needs crop_px (rescaled items differ in size until "
                                "they are cropped)")
        if self.with_dfi or self.haze_fraction > 0:
            missing = [s for s in self.samples if not s.has_depth]
            if missing:
                need = "with_dfi" if self.with_dfi else "haze_fraction > 0"
                raise SafelandError(f"{need} needs depth, but {len(missing)} sample(s) have none (first: "
                                    f"{missing[0].image_path}); use a dataset with depth, e.g. Mid-Air")
        n_haze = int(round(self.haze_fraction * len(self.samples)))
        perm = np.random.default_rng([self.seed, 0x4A5E]).permutation(len(self.samples))
        self.hazed = frozenset(int(i) for i in perm[:n_haze])

    def __len__(self) -> int:
        return len(self.samples)

    def set_epoch(self, epoch: int) -> None:
        """Change the augmentation draw (call once per epoch; the hazed subset stays fixed)."""
        self.epoch = int(epoch)

    # -- loading ---------------------------------------------------------------------------------------
    def _load(self, sample):
        image = _read_rgb(Path(sample.image_path))
        if sample.mask_path is None:
            raise SafelandError(f"{sample.image_path}: this sample has no mask; SafetyDataset needs labelled frames")
        mask = _read_mask(Path(sample.mask_path))
        if mask.shape[:2] != image.shape[:2]:
            raise SafelandError(f"{sample.mask_path}: mask is {mask.shape[1]}x{mask.shape[0]} px but image "
                                f"{sample.image_path} is {image.shape[1]}x{image.shape[0]} px; masks must match "
                                "their images")
        return image, mask

    def _depth(self, sample, shape):
        depth = load_depth_m(sample)
        if depth.shape != shape:
            src = sample.depth_path or sample.disparity_path
            raise SafelandError(f"{src}: depth is {depth.shape[1]}x{depth.shape[0]} px but image "
                                f"{sample.image_path} is {shape[1]}x{shape[0]} px")
        return depth

    def __getitem__(self, index: int) -> dict:
        if index < 0:
            index += len(self)
        sample = self.samples[index]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        image, mask = self._load(sample)
        src = sample.mask_path
        if self.resize_px is not None and not self.margin_px and not self.margin_sigma_px and \
                mask.dtype in (np.uint8, np.uint16):
            # Class look-up commutes with nearest-neighbour resampling, so shrink the mask first (4x fewer
            # pixels to convert for 1500x1000 -> 768x512). Margins are defined in original pixels: not then.
            h, w = self.resize_px
            mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST)
        layers: dict[str, np.ndarray] = {}
        if self.target in ("ranks", "both"):
            layers["ranks"] = to_ranks(mask, self.label_map, levels=self.levels, margin_px=self.margin_px, source=src)
        if self.target in ("scores", "both"):
            scores, valid = to_scores(mask, self.label_map, margin_sigma_px=self.margin_sigma_px,
                                      margin_px=self.margin_px, source=src, return_valid=True)
            layers["scores"], layers["valid"] = scores, valid.astype(np.uint8)
        hazed = index in self.hazed
        depth = None
        if self.with_dfi or hazed:
            depth = self._depth(sample, image.shape[:2])
        if self.with_dfi:
            from safeland.static.cues import dfi, up_from_pitch
            cues = np.asarray(dfi(depth, K=None, hfov_deg=sample.hfov_deg, up=up_from_pitch(sample.pitch_deg)),
                              dtype=np.float32)
            if cues.shape != image.shape[:2] + (3,):
                raise SafelandError(f"safeland.static.cues.dfi returned shape {cues.shape}, expected {image.shape[:2] + (3,)}")
            layers["dfi"] = cues
        if hazed:
            # Far-away (sky) depth -> infinity so that haze normalises the ground by its own depth range.
            layers["depth"] = np.where(depth >= SKY_DEPTH_M, np.inf, depth).astype(np.float32)

        image, layers = self._geometry(image, layers, rng)
        img = image.astype(np.float32) / 255.0
        if hazed:
            img = apply_haze(img, layers.pop("depth"))
        if self.augment:
            contrast = rng.uniform(0.8, 1.2)
            brightness = rng.uniform(-0.1, 0.1)
            img = np.clip((img - 0.5) * contrast + 0.5 + brightness, 0.0, 1.0)

        item = {"image": torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1), dtype=np.float32))}
        if self.target in ("ranks", "both"):
            item["ranks"] = torch.from_numpy(np.ascontiguousarray(layers["ranks"]).astype(np.int64))
        if self.target in ("scores", "both"):
            item["scores"] = torch.from_numpy(np.ascontiguousarray(layers["scores"], dtype=np.float32))
            item["valid"] = torch.from_numpy(np.ascontiguousarray(layers["valid"]).astype(bool))
        if self.with_dfi:
            item["dfi"] = torch.from_numpy(np.ascontiguousarray(np.clip(layers["dfi"], 0, 1).transpose(2, 0, 1),
                                                                dtype=np.float32))
        item["hazed"] = hazed
        item["id"] = sample.id
        return item

    # -- geometry ---------------------------------------------------------------------------------------
    _NEAREST = ("ranks", "valid", "depth")
    _PAD = {"ranks": 255, "valid": 0, "scores": 0.0, "dfi": 0.0, "depth": np.inf}  # padding = no label

    def _rescale(self, image: np.ndarray, layers: dict, rng: np.random.Generator):
        """Ground-scale augmentation: resize by a log-uniform factor, pad (targets ignored) up to the crop."""
        lo, hi = self.ground_scale
        f = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        H, W = image.shape[:2]
        h, w = max(1, int(round(H * f))), max(1, int(round(W * f)))
        if (h, w) != (H, W):
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
            layers = {k: cv2.resize(v, (w, h), interpolation=cv2.INTER_NEAREST if k in self._NEAREST
                                    else cv2.INTER_LINEAR) for k, v in layers.items()}
        ch, cw = self.crop_px
        ph, pw = max(0, ch - h), max(0, cw - w)
        if ph or pw:  # where the shrunk image is smaller than the crop
            mode = cv2.BORDER_REFLECT_101 if (ph < h and pw < w) else cv2.BORDER_REPLICATE
            image = cv2.copyMakeBorder(image, 0, ph, 0, pw, mode)
            layers = {k: cv2.copyMakeBorder(v, 0, ph, 0, pw, cv2.BORDER_CONSTANT, value=self._PAD[k])
                      for k, v in layers.items()}
        return image, layers

    def _geometry(self, image: np.ndarray, layers: dict, rng: np.random.Generator):
        if self.resize_px is not None:
            h, w = self.resize_px
            shrink = h * w < image.shape[0] * image.shape[1]
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
            layers = {k: cv2.resize(v, (w, h), interpolation=cv2.INTER_NEAREST if k in self._NEAREST
                                    else cv2.INTER_LINEAR) for k, v in layers.items()}
        if self.augment and self.ground_scale is not None:
            image, layers = self._rescale(image, layers, rng)
        if self.crop_px is not None:
            ch, cw = self.crop_px
            H, W = image.shape[:2]
            if ch > H or cw > W:
                raise SafelandError(f"crop_px {ch}x{cw} is larger than the (resized) image {H}x{W}; "
                                    "lower crop_px or raise resize_px")
            if self.augment:
                y0, x0 = int(rng.integers(0, H - ch + 1)), int(rng.integers(0, W - cw + 1))
            else:
                y0, x0 = (H - ch) // 2, (W - cw) // 2
            image = image[y0:y0 + ch, x0:x0 + cw]
            layers = {k: v[y0:y0 + ch, x0:x0 + cw] for k, v in layers.items()}
        if self.augment:
            ops = []
            if rng.random() < 0.5:
                ops.append(lambda a: a[:, ::-1])
            if rng.random() < 0.5:
                ops.append(lambda a: a[::-1, :])
            square = image.shape[0] == image.shape[1]
            k = int(rng.integers(0, 4)) if square else 2 * int(rng.integers(0, 2))
            if k:
                ops.append(lambda a, k=k: np.rot90(a, k, axes=(0, 1)))
            for op in ops:
                image = op(image)
                layers = {key: op(v) for key, v in layers.items()}
        return np.ascontiguousarray(image), {k: np.ascontiguousarray(v) for k, v in layers.items()}


def check_ground_scale(value) -> tuple[float, float] | None:
    """A ground-scale range: None, or (lo, hi) with 0 < lo <= hi <= 8 (factors of the native scale)."""
    if value is None:
        return None
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise SafelandError(f"ground_scale must be two factors [lo, hi] such as [0.25, 2.0], got {value!r}") from None
    if not (0 < lo <= hi <= 8) or not np.isfinite([lo, hi]).all():
        raise SafelandError(f"ground_scale must be [lo, hi] with 0 < lo <= hi <= 8 (e.g. [0.25, 2.0]), got {value!r}")
    return lo, hi


def concat_datasets(datasets: Sequence[SafetyDataset]) -> ConcatDataset:
    """Mix several SafetyDatasets into one (torch ConcatDataset); they must yield the same item keys.

    Each dataset keeps its own label map, so e.g. AeroScapes, Semantic Drone and Mid-Air ranks can be
    trained together; give them the same resize_px/crop_px so that items can be batched.
    """
    datasets = list(datasets)
    if not datasets:
        raise SafelandError("concat_datasets needs at least one dataset")
    first = datasets[0]
    for d in datasets[1:]:
        if (d.target, d.levels, d.with_dfi) != (first.target, first.levels, first.with_dfi):
            raise SafelandError("datasets to mix must share target, levels and with_dfi; got "
                                f"{(first.target, first.levels, first.with_dfi)} and {(d.target, d.levels, d.with_dfi)}")
    return ConcatDataset(datasets)
