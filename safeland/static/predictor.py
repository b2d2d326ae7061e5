"""`Predictor`: an RGB photo (any size) -> `SafetyMap` at the photo's resolution.

    from safeland.static.predictor import Predictor
    pred = Predictor.load("default")            # or a checkpoint path, or an exported .onnx file
    smap = pred.predict(rgb)                     # rgb uint8 (H, W, 3) -> SafetyMap (H, W)

How any image size is handled (the documented choice):
1. **Working resolution.** The network sees the photo resized so that its short side equals the short side
   it was trained at (`data.resize_px` of the checkpoint's config, e.g. 288 px for the default model), because
   a CNN trained at one ground scale misreads objects shown 3-10x larger. `resize_short_px=None` keeps the
   native resolution; an int sets it.
2. **Tiling.** If the working image is larger than `tile_px` in either direction, it is cut into overlapping
   tiles of `tile_px` (default 512, overlap `overlap_px` = 64) and the tiles are blended: score and confidence
   are averaged with weights that ramp linearly from the tile border over the overlap (so seams disappear);
   each pixel's rank comes from the tile where that weight is largest (ranks cannot be averaged).
   Images that fit one tile are padded (reflection) to a multiple of 32 and run in one pass.
3. **Back to the input size.** Score and confidence are resized bilinearly, ranks by nearest neighbour.

Backends: "torch" (a safeland checkpoint) and "onnx" (onnxruntime; a .onnx file, or a checkpoint exported in
memory on load). Both run the same `InferenceWrapper` graph, so they agree to ~1e-5.
"""

from __future__ import annotations

import copy
import functools
import os
import time

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.machine import cap_threads
from safeland.ground import ModelGround
from safeland.types import check_gsd
from safeland.io import MIN_IMAGE_PX
from safeland.static.merge import CautiousPasses, disagreement, merge_cautious, refuse_where
from safeland.types import SafetyMap

MULTIPLE = 32
# Working-resolution factors of `predict_cautious` (landing decisions): the training resolution and twice it.
LANDING_ZOOMS = (1.0, 2.0)
# Views of `predict_checked` (the refusal on unfamiliar ground): the horizontal mirror of the photo and the
# photo at half the working resolution; see `disagreement`.
CHECK_VIEWS = ("flip", 0.5)


class _TorchRunner:
    def __init__(self, model, threads: int | None = None, device: str = "cpu", rank_threshold: float = 0.5):
        import torch

        from safeland.models import InferenceWrapper

        if threads:
            torch.set_num_threads(cap_threads(int(threads)))
        self.device = torch.device(device)
        self.wrapper = InferenceWrapper(model.float().eval(), rank_threshold=rank_threshold).eval().to(self.device)
        self.needs_dfi = model.input_mode != "rgb"

    def __call__(self, image: np.ndarray, dfi: np.ndarray | None = None):
        import torch

        if self.needs_dfi and dfi is None:
            raise SafelandError("this model needs a DFI input (depth, flatness, inclination): pass dfi")
        with torch.inference_mode():
            x = torch.from_numpy(image).to(self.device)
            d = torch.from_numpy(dfi).to(self.device) if self.needs_dfi else None
            score, ranks, conf = self.wrapper(x, d)
        return score[0].cpu().numpy(), ranks[0].cpu().numpy(), conf[0].cpu().numpy()


def _pad(arr: np.ndarray, h: int, w: int) -> np.ndarray:
    """Pad (C,H,W) at the bottom/right to (C,h,w) by reflection (edge copy where reflection cannot reach)."""
    ph, pw = h - arr.shape[1], w - arr.shape[2]
    if ph == 0 and pw == 0:
        return arr
    mode = "reflect" if (ph < arr.shape[1] and pw < arr.shape[2]) else "edge"
    return np.pad(arr, ((0, 0), (0, ph), (0, pw)), mode=mode)


def _ceil32(n: int) -> int:
    return int(-(-n // MULTIPLE) * MULTIPLE)


def _ramp(n: int, overlap: int, at_start: bool, at_end: bool) -> np.ndarray:
    """1-D blending weight of a tile: rises linearly over `overlap` px at inner borders, flat elsewhere."""
    w = np.ones(n, dtype=np.float32)
    if overlap > 0:
        r = (np.arange(overlap, dtype=np.float32) + 0.5) / overlap
        if not at_start:
            w[:overlap] = np.minimum(w[:overlap], r)
        if not at_end:
            w[-overlap:] = np.minimum(w[-overlap:], r[::-1])
    return w


def _tile_starts(size: int, tile: int, overlap: int) -> list[int]:
    if size <= tile:
        return [0]
    stride = tile - overlap
    starts = list(range(0, size - tile, stride)) + [size - tile]
    return sorted(set(starts))


def _takes_gsd(method):
    """Gives a `predict*` method the keyword `gsd_m=None`: the photo's ground resolution in metres per pixel,
    with which the call runs on `self.at_ground(gsd_m)`."""

    @functools.wraps(method)
    def run(self, *args, gsd_m: float | None = None, **kwargs):
        return method(self if gsd_m is None else self.at_ground(gsd_m), *args, **kwargs)

    return run


class Predictor:
    """Safety maps from photos with a trained model (see the module docstring for sizes and tiling).

    Args:
        runner: callable (image (1,3,h,w) float32, dfi or None) -> (score, ranks, confidence) (h,w) arrays.
        levels: ranks of the model (5).
        input_mode: "rgb", "dfi" or "fusion".
        resize_short_px: working short side in px, None = native resolution.
        tile_px: largest working side run in one pass; larger images are tiled. Multiple of 32.
        overlap_px: tile overlap used for blending.
        output_kind: what the network predicts ("ordinal", "classes" or "score": the Ch. 3 3-grade score).
        ground: the model's working and training ground resolutions (`safeland.ground.ModelGround`, from its
            checkpoint); with it, every `predict*` method takes `gsd_m=` (the photo's metres per pixel) and
            resamples the photo so that the ground appears at the working resolution (`at_ground`).
    """

    def __init__(self, runner, *, levels: int = 5, input_mode: str = "rgb", resize_short_px: int | None = None,
                 tile_px: int = 512, overlap_px: int = 64, name: str = "", output_kind: str = "ordinal",
                 rank_threshold: float = 0.5, ground: ModelGround | None = None):
        if tile_px < MULTIPLE or tile_px % MULTIPLE:
            raise SafelandError(f"tile_px must be a positive multiple of {MULTIPLE}, got {tile_px}")
        if not (0 <= overlap_px < tile_px):
            raise SafelandError(f"overlap_px must be in [0, tile_px), got {overlap_px}")
        if resize_short_px is not None and int(resize_short_px) < MULTIPLE:
            raise SafelandError(f"resize_short_px must be at least {MULTIPLE} px, got {resize_short_px}")
        self.runner = runner
        self.levels = levels
        self.input_mode = input_mode
        self.resize_short_px = int(resize_short_px) if resize_short_px is not None else None
        self.tile_px = int(tile_px)
        self.overlap_px = int(overlap_px)
        self.name = name
        self.output_kind = output_kind
        self.rank_threshold = float(rank_threshold)  # what the runner decodes with (reported, not applied here)
        self.network_s = 0.0  # seconds spent inside the network (runner calls), for throughput figures
        self.network_calls = 0
        self.ground = ground  # the ground resolutions the model knows (None: it records none)
        self.input_gsd_m: float | None = None  # set on the copy `at_ground` returns

    @classmethod
    def load(cls, model: str | os.PathLike = "default", backend: str = "torch", tile_px: int = 512,
             overlap_px: int = 64, resize_short_px: int | None | str = "auto", threads: int | None = None,
             device: str = "cpu", rank_threshold: float | None = None) -> "Predictor":
        """Load a model for inference.

        Args:
            model: "default" (the shipped model), a safeland checkpoint path, or an exported .onnx file.
            backend: "torch", "onnx" (onnxruntime; a checkpoint is exported once and cached, see
                `safeland.models.onnx.cached_onnx_runner`) or "auto" (onnx when onnxruntime and onnx are installed).
            tile_px, overlap_px: tiling of large images (see module docstring).
            resize_short_px: "auto" = the training resolution stored with the model; None = native; or px.
            threads: intra-op threads for the backend (None = library default).
            device: torch device for the torch backend.
            rank_threshold: ordinal models: give rank >= k only where P(Y >= k) exceeds this (None = the
                model's own: 0.5, or what an .onnx file was exported with). 0.75 is the cost-sensitive choice
                for the asymmetric cost (alpha 1, beta 3): fewer optimistic errors, a little less mIoU.
        """
        from safeland.models.onnx import OnnxRunner, cached_onnx_runner, model_metadata

        if backend == "auto":
            backend = default_backend()
        if backend not in ("torch", "onnx"):
            raise SafelandError(f"backend {backend!r} is unknown; use torch, onnx or auto")
        is_onnx_file = str(model).lower().endswith(".onnx")
        if is_onnx_file:
            if backend != "onnx":
                raise SafelandError(f"backend {backend!r}: {model} is an ONNX file, which runs only with "
                                    "backend 'onnx'")
            runner = OnnxRunner(model, threads=threads)
            meta = runner.metadata
            if not meta:
                raise SafelandError(f"{model}: not a safeland ONNX export (no 'safeland' metadata); "
                                    "export it with safeland export")
            baked = float(meta.get("rank_threshold", 0.5))
            if rank_threshold is not None:
                from safeland.models.decode import check_rank_threshold

                check_rank_threshold(rank_threshold, str(meta.get("output_kind", "ordinal")))
            if rank_threshold is not None and float(rank_threshold) != baked:
                raise SafelandError(f"{model}: this ONNX file decodes with rank threshold {baked:g}; export it "
                                    f"again with rank_threshold {rank_threshold:g}")
        elif backend == "onnx":  # exported once per checkpoint, then read from the cache (no torch import)
            runner = cached_onnx_runner(model, rank_threshold=rank_threshold, threads=threads)
            meta = runner.metadata
        else:
            from safeland.models import load_model

            net, ckpt = load_model(model, return_checkpoint=True)
            meta = model_metadata(net, ckpt.get("config"), ckpt.get("extra"))  # the file is read once
            # InferenceWrapper validates it for this model
            meta["rank_threshold"] = 0.5 if rank_threshold is None else float(rank_threshold)
            runner = _TorchRunner(net, threads=threads, device=device, rank_threshold=meta["rank_threshold"])
        resize = meta.get("resize_short_px") if resize_short_px == "auto" else resize_short_px
        return cls(runner, levels=int(meta.get("levels", 5)), input_mode=meta.get("input_mode", "rgb"),
                   resize_short_px=resize, tile_px=tile_px, overlap_px=overlap_px, name=str(model),
                   output_kind=str(meta.get("output_kind", "ordinal")),
                   rank_threshold=float(meta.get("rank_threshold", 0.5)),
                   ground=ModelGround.from_record(meta.get("ground")))

    # ----------------------------------------------------------------------------------------- predict
    def _check_rgb(self, rgb) -> None:
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            got = f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
            raise SafelandError(f"predict expects an RGB uint8 (H, W, 3) image, got {got}; "
                                "read photos with safeland.io.read_image")
        if min(rgb.shape[:2]) < MIN_IMAGE_PX:
            raise SafelandError(f"the image is too small ({rgb.shape[1]}x{rgb.shape[0]} px); need at least "
                                f"{MIN_IMAGE_PX}x{MIN_IMAGE_PX}")

    def _check_inputs(self, rgb, dfi):
        self._check_rgb(rgb)
        if self.input_mode != "rgb":
            if dfi is None:
                raise SafelandError(f"this {self.input_mode}-mode model needs a DFI input "
                                    "(depth, flatness, inclination): pass dfi")
            dfi = np.asarray(dfi, dtype=np.float32)
            if dfi.shape != rgb.shape:
                raise SafelandError(f"the DFI array has shape {dfi.shape}; expected {rgb.shape} like the image")
        return dfi

    def _working_size(self, h: int, w: int, zoom: float = 1.0) -> tuple[int, int]:
        if self.input_gsd_m is not None:
            s = self.ground.resize_factor(self.input_gsd_m)
        elif self.resize_short_px is None:
            return h, w
        else:
            s = self.resize_short_px / min(h, w)
        if zoom > 1.0:  # a finer working resolution never goes beyond the photo's own pixels
            s = max(s, min(s * zoom, 1.0))
        elif zoom < 1.0:  # a coarser one (a disagreement view, `predict_views`)
            s *= zoom
        return max(MULTIPLE, int(round(h * s))), max(MULTIPLE, int(round(w * s)))

    @_takes_gsd
    def predict(self, rgb: np.ndarray, dfi: np.ndarray | None = None) -> SafetyMap:
        """Safety map of one photo.

        Args:
            rgb: uint8 (H, W, 3) RGB image, any size >= 8x8.
            dfi: float (H, W, 3) in [0, 1] (depth, flatness, inclination), only for dfi/fusion models.
            gsd_m: the photo's ground resolution in metres per pixel, where known (every `predict*` method
                takes it): the photo is resampled to the model's working ground resolution (`at_ground`).

        Returns:
            SafetyMap at (H, W): score float32 in [0, 1], ranks uint8 0..levels-1, confidence float32 in [0, 1].
        """
        return self._predict_at(rgb, self._check_inputs(rgb, dfi), 1.0)

    @_takes_gsd
    def predict_cautious(self, rgb: np.ndarray, dfi: np.ndarray | None = None,
                         zooms: tuple[float, ...] = LANDING_ZOOMS) -> SafetyMap:
        """The most cautious of the maps predicted at several working resolutions: for landing decisions.

        The network works at its training short side (e.g. 256 px for a 1000 px photo), where an object of
        a few photo pixels (a 10 cm weed or brick at 2 cm/px) is about one model pixel and vanishes. Run again
        at `zoom` x that short side (capped at the photo's own size), the same network resolves such objects.
        The maps are merged pixel by pixel with `merge_cautious` (lowest rank, confidence and score), so a
        pixel is landable only where every resolution calls it landable. Costs about 1 + zoom^2 passes.

        Args:
            rgb, dfi: as `predict`.
            zooms: working-resolution factors (1 = the training resolution); default (1, 2).

        Returns:
            SafetyMap at (H, W), as `predict`.
        """
        return merge_cautious(self.predict_zooms(rgb, dfi, zooms))

    @_takes_gsd
    def predict_with_cautious(self, rgb: np.ndarray, dfi: np.ndarray | None = None,
                              zooms: tuple[float, ...] = LANDING_ZOOMS,
                              needed=None) -> tuple[SafetyMap, SafetyMap]:
        """(`predict` map, `predict_cautious` map over `zooms`) with the 1x pass run once for both.

        needed: optional `f(map_1x) -> bool (H, W)`, the pixels where the finer passes can change what the
            caller decides (landing: the pixels landable on the 1x map, `landing.landable_mask`: the merge
            only lowers a map, so elsewhere it cannot make ground landable). Only the tiles of the finer
            passes that those pixels, grown by 3 px, need are run (`CautiousPasses.require`); pixels no run
            tile covers keep the 1x values. Every needed pixel keeps exactly the value of the full
            computation. Only with 1 among `zooms`.
        """
        zs = check_zooms(zooms)
        if needed is None or 1.0 not in zs:
            dfi = self._check_inputs(rgb, dfi)
            maps = [self._predict_at(rgb, dfi, z) for z in zs]
            first = maps[zs.index(1.0)] if 1.0 in zs else self._predict_at(rgb, dfi, 1.0)
            return first, merge_cautious(maps)
        passes = self.cautious_passes(rgb, dfi, zs)
        passes.require_needed(needed(passes.first))
        return passes.first, passes.merged()

    @_takes_gsd
    def cautious_passes(self, rgb: np.ndarray, dfi: np.ndarray | None = None,
                        zooms: tuple[float, ...] = LANDING_ZOOMS) -> "CautiousPasses":
        """The 1x map of a photo, with the finer passes of `zooms` run tile by tile when asked
        (`CautiousPasses`; `safeland.landing.select_sites_cautious` asks only where the sites are)."""
        zs = check_zooms(zooms)
        if 1.0 not in zs:
            raise SafelandError(f"cautious passes run on top of the 1x map: zooms must include 1, got {zooms!r}")
        return CautiousPasses(self, rgb, self._check_inputs(rgb, dfi), [z for z in zs if z != 1.0])

    @_takes_gsd
    def predict_zooms(self, rgb: np.ndarray, dfi: np.ndarray | None = None,
                      zooms: tuple[float, ...] = LANDING_ZOOMS) -> list[SafetyMap]:
        """One SafetyMap per working-resolution factor in `zooms` (1 = `predict`), all at (H, W)."""
        dfi = self._check_inputs(rgb, dfi)
        return [self._predict_at(rgb, dfi, z) for z in check_zooms(zooms)]

    @_takes_gsd
    def predict_views(self, rgb: np.ndarray, dfi: np.ndarray | None = None,
                      views: tuple = CHECK_VIEWS) -> list[SafetyMap]:
        """One SafetyMap per view, all at (H, W) and aligned with the photo: "flip" = the map of the
        horizontally mirrored photo, mirrored back; a number z = the map at z x the working resolution
        (as `predict_zooms`; 0.5 = half the training short side)."""
        dfi = self._check_inputs(rgb, dfi)
        out = []
        for v in check_views(views):
            if v == "flip":
                m = self._predict_at(np.ascontiguousarray(rgb[:, ::-1]), None if dfi is None else
                                     np.ascontiguousarray(dfi[:, ::-1]), 1.0)
                back = {k: None if a is None else np.ascontiguousarray(a[:, ::-1])
                        for k, a in (("score", m.score), ("ranks", m.ranks), ("confidence", m.confidence))}
                out.append(SafetyMap(**back, levels=m.levels))
            else:
                out.append(self._predict_at(rgb, dfi, float(v)))
        return out

    @_takes_gsd
    def predict_checked(self, rgb: np.ndarray, dfi: np.ndarray | None = None, zooms: tuple = LANDING_ZOOMS,
                        views: tuple = CHECK_VIEWS, max_disagreement: float = 0.25,
                        needed=None, members: tuple = ()) -> tuple[SafetyMap, SafetyMap]:
        """(`predict` map, the map to land on): `predict_with_cautious` over `zooms`, where in addition every
        pixel on which the 1x map, its `views` and the maps of the ensemble `members` disagree by more than
        `max_disagreement` becomes unknown.

        The views (default: the mirrored photo and half the working resolution) show the same ground, so
        a model that knows the ground should give them the same score, and where it has not learnt the
        ground (other terrain, other ground scales) its reading may drift between them; a consistent
        error does not (docs/landing.md measures what this catches). `disagreement` measures that
        drift per pixel (highest minus lowest score over the 1x map and the views, 0..1; one rank =
        0.25) and `refuse_where` marks the pixels above the threshold unknown (rank 255, confidence 0),
        which every landing rule counts as unsafe. The views are also merged into the landing map with
        `merge_cautious`. Costs 1 + 0.25 passes more than `predict_with_cautious` with the default views.

        `members` are other models of the same kind trained independently (another seed: an ensemble);
        where this model has not learnt the ground, independently trained models tend to err differently,
        while on familiar ground they agree. Their 1x maps join the views (in the spread and the merge).

        Args:
            rgb, dfi, zooms, needed: as `predict_with_cautious` (`needed` sees the checked 1x map); the
                checked 1x map is always part of the landing map, whether or not `zooms` lists 1.
            views: see `predict_views`; () = none.
            max_disagreement: the largest score spread, in [0, 1], at which a pixel may still be landed on.
            members: other `Predictor`s, each seeing the photo as it does (same ground scale); () = none.
        """
        t = check_max_disagreement(max_disagreement)
        dfi = self._check_inputs(rgb, dfi)
        first = self._predict_at(rgb, dfi, 1.0)
        others = (self.predict_views(rgb, dfi, views) if views else []) + self.predict_members(rgb, dfi, members)
        spread = disagreement([first] + others)
        checked = refuse_where(merge_cautious([first] + others), spread > t)
        finer = [z for z in check_zooms(zooms) if z != 1.0]
        if not finer:
            return first, checked
        passes = CautiousPasses(self, rgb, dfi, finer, first=first)
        passes.require_needed(np.ones(first.shape, bool) if needed is None else needed(checked))
        # passes.merged() is the 1x map wherever no finer tile ran; `checked` is never above the 1x map
        return first, merge_cautious([checked, passes.merged()])

    @_takes_gsd
    def predict_members(self, rgb: np.ndarray, dfi: np.ndarray | None = None, members: tuple = ()) -> list[SafetyMap]:
        """The 1x maps of the ensemble `members` (other `Predictor`s) for a photo, checked to be comparable
        with this model's (same number of ranks)."""
        out = []
        for m in members:
            if not isinstance(m, Predictor) or m.levels != self.levels:
                got = f"{m.levels} ranks" if isinstance(m, Predictor) else type(m).__name__
                raise SafelandError(f"ensemble members must be Predictors of {self.levels}-rank models; got {got}")
            out.append(m.predict(rgb, dfi if m.input_mode != "rgb" else None, gsd_m=self.input_gsd_m))
        return out

    def at_ground(self, gsd_m: float) -> "Predictor":
        """This predictor for photos of ground resolution `gsd_m` (metres per pixel; what every `predict*`
        method's `gsd_m=` uses).

        The returned copy (same network) resizes each photo by `gsd_m / ground.working_m`, so that the network
        sees the ground at its working resolution whatever the altitude or camera: a photo at 1 cm/px is shrunk
        4x for a model working at 4 cm/px, one at 8 cm/px enlarged, but never beyond the coarsest resolution the
        model resolves (`ground.resolves_m`: enlarging adds no detail). On a photo coarser than that, the maps'
        confidence is scaled by `resolves_m / gsd_m` and `ground_refusal` says why landing is refused. A model
        that records no ground resolution keeps its short-side rule (documented in docs/ground_scale.md).
        """
        gsd = check_gsd("gsd_m", gsd_m)
        if self.ground is None:
            return self
        clone = copy.copy(self)
        clone.input_gsd_m = gsd
        return clone

    def ground_refusal(self, gsd_m: float | None) -> str | None:
        """Why no landing may be decided on a photo of ground resolution `gsd_m`: coarser than this model
        resolves (None = it resolves it, or the resolution or the model's band is unknown)."""
        if gsd_m is None or self.ground is None or self.ground.resolves(gsd_m):
            return None
        return self.ground.too_coarse(gsd_m)

    def for_ground_scale(self, factor: float) -> "Predictor":
        """This predictor for photos at `factor` x the ground resolution of the ones it was trained on.

        A photo shrunk by `factor` (0.5 = each pixel covers twice the ground, as from twice the altitude)
        would be resized back to the training short side by `predict`, hiding the change of ground scale.
        The returned copy (same network) scales its working short side by `factor` too, so the network
        sees the ground at `factor` x its training scale (e.g. 0.25 ~ an 8 cm/px orthophoto for 2 cm/px
        training photos). A predictor at native resolution (`resize_short_px` None) is returned as is.
        """
        f = positive_factor(factor)
        clone = copy.copy(self)
        if self.resize_short_px is not None:
            clone.resize_short_px = max(MULTIPLE, int(round(self.resize_short_px * f)))
        return clone

    def working_image(self, rgb: np.ndarray, zoom: float = 1.0) -> np.ndarray:
        """The network's RGB input for a photo: (3, h, w) float32 in [0, 1] at the working resolution (not
        padded)."""
        self._check_rgb(rgb)
        return self._working_input(rgb, None, zoom)[0]

    def _working_input(self, rgb: np.ndarray, dfi: np.ndarray | None, zoom: float):
        """The network's input at one zoom: (x (3, h, w) float32, dfi (3, h, w) or None)."""
        h0, w0 = rgb.shape[:2]
        h, w = self._working_size(h0, w0, zoom)
        if (h, w) != (h0, w0):
            interp = cv2.INTER_AREA if h < h0 else cv2.INTER_LINEAR
            img = cv2.resize(rgb, (w, h), interpolation=interp)
            d = cv2.resize(dfi, (w, h), interpolation=cv2.INTER_LINEAR) if dfi is not None else None
        else:
            img, d = rgb, dfi
        x = (img.astype(np.float32) / 255.0).transpose(2, 0, 1)
        dx = np.clip(d, 0, 1).transpose(2, 0, 1).astype(np.float32) if d is not None else None
        return x, dx

    def _to_map(self, score, ranks, conf, shape: tuple[int, int]) -> SafetyMap:
        """Working-resolution maps back at the photo's size (bilinear score/confidence, nearest ranks)."""
        h0, w0 = shape
        if score.shape != (h0, w0):
            score = cv2.resize(score, (w0, h0), interpolation=cv2.INTER_LINEAR)
            conf = cv2.resize(conf, (w0, h0), interpolation=cv2.INTER_LINEAR)
            ranks = cv2.resize(ranks.astype(np.uint8), (w0, h0), interpolation=cv2.INTER_NEAREST)
        if self.input_gsd_m is not None and not self.ground.resolves(self.input_gsd_m):
            conf = conf * np.float32(self.ground.resolves_m / self.input_gsd_m)  # it cannot see this ground well
        # clip makes the copies; astype(copy=False) only converts what is not float32 / uint8 already
        return SafetyMap(score=np.clip(score, 0, 1).astype(np.float32, copy=False),
                         ranks=ranks.astype(np.uint8, copy=False),
                         confidence=np.clip(conf, 0, 1).astype(np.float32, copy=False), levels=self.levels)

    def _predict_at(self, rgb: np.ndarray, dfi: np.ndarray | None, zoom: float) -> SafetyMap:
        """The map at one zoom."""
        x, dx = self._working_input(rgb, dfi, zoom)
        return self._to_map(*self._run_tiled(x, dx), rgb.shape[:2])

    def _run_one(self, x: np.ndarray, d: np.ndarray | None):
        """x (3,h,w) -> maps (h,w), padding to a multiple of 32 around the call."""
        h, w = x.shape[1:]
        H, W = _ceil32(h), _ceil32(w)
        xp = _pad(x, H, W)[None]
        dp = _pad(d, H, W)[None] if d is not None else None
        t = time.perf_counter()
        score, ranks, conf = self.runner(np.ascontiguousarray(xp), None if dp is None else np.ascontiguousarray(dp))
        self.network_s += time.perf_counter() - t
        self.network_calls += 1
        return (np.asarray(score, np.float32)[:h, :w], np.asarray(ranks)[:h, :w].astype(np.int64),
                np.asarray(conf, np.float32)[:h, :w])

    def _tile_grid(self, h: int, w: int) -> list[tuple[int, int, tuple[slice, slice]]]:
        """(row index, column index, slices) of the tiles of an (h, w) working image, in row-major order
        (one tile when the image fits)."""
        t = self.tile_px
        if h <= t and w <= t:
            return [(0, 0, (slice(0, h), slice(0, w)))]
        th, tw = min(t, h), min(t, w)
        ys, xs = _tile_starts(h, th, self.overlap_px), _tile_starts(w, tw, self.overlap_px)
        return [(yi, xi, (slice(y0, y0 + th), slice(x0, x0 + tw))) for yi, y0 in enumerate(ys)
                for xi, x0 in enumerate(xs)]

    def _run_tiled(self, x: np.ndarray, d: np.ndarray | None, cache: dict | None = None):
        """Maps of a working image, its tiles blended. With `cache` ({(row, col): tile outputs}), only the
        cached tiles are blended (the caller runs the ones it needs); their pixels are left at 0 where no
        cached tile covers them. The blend adds the tiles in row-major order either way, so a pixel whose
        covering tiles are all cached gets exactly the value of the full computation."""
        h, w = x.shape[1:]
        grid = self._tile_grid(h, w)
        if len(grid) == 1 and cache is None:
            return self._run_one(x, d)
        th, tw = grid[0][2][0].stop, grid[0][2][1].stop
        n_y, n_x = grid[-1][0] + 1, grid[-1][1] + 1
        score = np.zeros((h, w), np.float32)
        conf = np.zeros((h, w), np.float32)
        weight = np.zeros((h, w), np.float32)
        best_w = np.full((h, w), -1.0, np.float32)
        ranks = np.zeros((h, w), np.int64)
        for yi, xi, sl in grid:
            if cache is None:
                s, r, c = self._run_one(x[:, sl[0], sl[1]], None if d is None else d[:, sl[0], sl[1]])
            elif (yi, xi) in cache:
                s, r, c = cache[(yi, xi)]
            else:
                continue
            if len(grid) == 1:
                return s, r, c
            wy = _ramp(th, self.overlap_px, yi == 0, yi == n_y - 1)
            wx = _ramp(tw, self.overlap_px, xi == 0, xi == n_x - 1)
            wt = wy[:, None] * wx[None, :]
            score[sl] += wt * s
            conf[sl] += wt * c
            weight[sl] += wt
            take = wt > best_w[sl]
            np.copyto(ranks[sl], r, where=take)  # in place: as np.where(take, r, ranks[sl]), no new arrays
            np.copyto(best_w[sl], wt, where=take)
        safe_w = np.maximum(weight, 1e-12)  # 0 only where no tile ran
        return score / safe_w, ranks, conf / safe_w


def default_backend() -> str:
    """"onnx" when onnxruntime and onnx are installed (about 3x faster on a CPU), else "torch"."""
    import importlib.util

    have = all(importlib.util.find_spec(m) is not None for m in ("onnxruntime", "onnx"))
    return "onnx" if have else "torch"


def check_zooms(zooms) -> tuple[float, ...]:
    """Validate working-resolution factors (`--zooms`): a non-empty sequence of numbers in (0, 8]."""
    zs = tuple(zooms)
    if not zs or any(not (isinstance(z, (int, float)) and 0 < z <= 8) for z in zs):
        raise SafelandError(f"zooms must be working-resolution factors in (0, 8], e.g. 1,2; got {zooms!r}")
    return tuple(float(z) for z in zs)


def check_views(views) -> tuple:
    """Validate disagreement views: "flip" or working-resolution factors in (0, 8] (e.g. ("flip", 0.5))."""
    vs = tuple(views)
    bad = [v for v in vs if v != "flip" and not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 and 0 < v <= 8)]
    if bad:
        raise SafelandError(f"views must be 'flip' or working-resolution factors in (0, 8], e.g. flip,0.5; "
                            f"got {bad[0]!r}")
    return tuple(v if v == "flip" else float(v) for v in vs)


def check_max_disagreement(value) -> float:
    """Validate a disagreement threshold: a score spread in [0, 1] (one rank = 0.25)."""
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise SafelandError(f"max_disagreement must be a number in [0, 1], got {value!r}") from None
    if not 0.0 <= t <= 1.0:
        raise SafelandError(f"max_disagreement must be a score spread in [0, 1] (one rank = 0.25), got {value!r}")
    return t


def positive_factor(value) -> float:
    """A ground-scale factor: a finite number in (0, 8]."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise SafelandError(f"the ground-scale factor must be a number in (0, 8], e.g. 0.5, got {value!r}") from None
    if not 0.0 < f <= 8.0:
        raise SafelandError(f"the ground-scale factor must be a number in (0, 8], e.g. 0.5, got {value!r}")
    return f
