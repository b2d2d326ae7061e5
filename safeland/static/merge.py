"""Merges of several safety maps of one photo, which landing decisions read: the cautious merge (the lowest
rank, score and confidence of each pixel), the disagreement between maps and the refusal where they disagree,
and `CautiousPasses`, the finer passes of a `Predictor` run tile by tile where a decision needs them."""

from __future__ import annotations

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.types import IGNORE, SafetyMap


class CautiousPasses:
    """The 1x map of one photo and its finer passes (`zooms` other than 1), run tile by tile on demand.

    `require(region)` runs the finer passes' tiles (each at most once) that the photo pixels of `region`
    need; `merged()` is then the cautious merge (`merge_cautious`) of the 1x map and every finer pass on
    the pixels in `exact`, and the 1x map elsewhere. A pixel is in `exact` when every working pixel its
    value is read from (bilinear resize back to the photo) lies only in tiles that have run, so there it
    equals the full `Predictor.predict_cautious` bit for bit; elsewhere the merge is the 1x map, which is
    never more cautious than the full merge (it only lowers a map). `tiles_run` / `tiles_total` count the
    finer passes' tiles.
    """

    def __init__(self, predictor, rgb: np.ndarray, dfi: np.ndarray | None, finer: list[float],
                 first: SafetyMap | None = None):
        self.predictor = predictor
        self.shape = rgb.shape[:2]
        self.first = predictor._predict_at(rgb, dfi, 1.0) if first is None else first  # given: already run
        self._passes = []
        for z in finer:
            x, dx = predictor._working_input(rgb, dfi, z)
            self._passes.append({"x": x, "d": dx, "grid": predictor._tile_grid(*x.shape[1:]), "cache": {}})
        self.exact = np.zeros(self.shape, bool) if finer else np.ones(self.shape, bool)
        self._merged: SafetyMap | None = self.first if not finer else None

    @property
    def tiles_total(self) -> int:
        return sum(len(p["grid"]) for p in self._passes)

    @property
    def tiles_run(self) -> int:
        return sum(len(p["cache"]) for p in self._passes)

    def require(self, region: np.ndarray) -> int:
        """Run the tiles the pixels of `region` (bool (H, W)) need; return how many new tiles ran."""
        region = np.asarray(region, bool)
        if region.shape != self.shape:
            raise SafelandError(f"the region must have the photo's shape {self.shape}, got {region.shape}")
        region = region & ~self.exact
        if not region.any():
            return 0
        ran = 0
        h0, w0 = self.shape
        for p in self._passes:
            h, w = p["x"].shape[1:]
            # working pixels a needed photo pixel's bilinear resize reads, grown by 2 px
            work = region if (h, w) == (h0, w0) else \
                cv2.resize(region.astype(np.uint8) * 255, (w, h), interpolation=cv2.INTER_AREA) > 0
            work = cv2.dilate(work.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            ran += self._run_tiles(p, [(yi, xi) for yi, xi, sl in p["grid"] if work[sl].any()])
        if ran:
            self._update_exact()
        if (region & ~self.exact).any():  # not expected; never leave a required pixel inexact
            ran += sum(self._run_tiles(p, [(yi, xi) for yi, xi, _ in p["grid"]]) for p in self._passes)
            self._update_exact()
        if ran:
            self._merged = None
        return ran

    def require_needed(self, mask) -> int:
        """`require` for a caller's `needed` mask (bool (H, W)), grown by 3 px first: the bilinear resize back to
        the photo and the rectified ground raster read a little beyond each needed pixel."""
        mask = np.asarray(mask, bool)
        if mask.shape != self.shape:
            raise SafelandError(f"needed must return a mask of the map's shape {self.shape}, got {mask.shape}")
        return self.require(cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0)

    def _run_tiles(self, p: dict, tiles: list[tuple[int, int]]) -> int:
        ran = 0
        for yi, xi, sl in p["grid"]:
            if (yi, xi) in tiles and (yi, xi) not in p["cache"]:
                d = p["d"]
                p["cache"][(yi, xi)] = self.predictor._run_one(p["x"][:, sl[0], sl[1]],
                                                               None if d is None else d[:, sl[0], sl[1]])
                ran += 1
        return ran

    def _update_exact(self) -> None:
        h0, w0 = self.shape
        exact = np.ones(self.shape, bool)
        for p in self._passes:
            h, w = p["x"].shape[1:]
            missing = np.zeros((h, w), np.uint8)  # working pixels some tile not yet run covers
            for yi, xi, sl in p["grid"]:
                if (yi, xi) not in p["cache"]:
                    missing[sl] = 1
            # a photo pixel reads working pixels within 1 px of its nearest one: grow the gaps by 2
            missing = cv2.dilate(missing, np.ones((5, 5), np.uint8))
            if (h, w) != (h0, w0):
                missing = cv2.resize(missing, (w0, h0), interpolation=cv2.INTER_NEAREST)
            exact &= missing == 0
        self.exact = exact

    def merged(self) -> SafetyMap:
        """The cautious merge where `exact`, the 1x map elsewhere (cached until more tiles run)."""
        if self._merged is None:
            merged = self.first
            for p in self._passes:
                if p["cache"]:
                    m = self.predictor._to_map(*self.predictor._run_tiled(p["x"], p["d"], p["cache"]), self.shape)
                    merged = merge_where(merged, m, self.exact)
            self._merged = merged
        return self._merged


def merge_where(base: SafetyMap, other: SafetyMap, where: np.ndarray) -> SafetyMap:
    """`merge_cautious([base, other])` on the pixels `where`, `base` elsewhere, in one pass per array: bit for
    bit `merge_cautious([base, SafetyMap(np.where(where, other, base)...)])` (the minimum of a value and
    itself is the value), without building that map. Ranks: 255 (unknown) wins, else the lower rank. Both
    maps as `_to_map` makes them (ranks and confidence set)."""
    score = np.array(base.score, np.float32)
    np.minimum(score, np.asarray(other.score, np.float32), out=score, where=where)
    conf = np.array(base.confidence, np.float32)
    np.minimum(conf, np.asarray(other.confidence, np.float32), out=conf, where=where)
    # rank + 1 wraps 255 (unknown) to 0, so the minimum of the shifted ranks keeps it; - 1 wraps it back
    lo = np.minimum(np.asarray(base.ranks, np.uint8) + np.uint8(1), np.asarray(other.ranks, np.uint8) + np.uint8(1))
    ranks = np.where(where, lo - np.uint8(1), np.asarray(base.ranks, np.uint8))
    return SafetyMap(score=score, ranks=ranks, confidence=conf, levels=base.levels)


def disagreement(maps: list[SafetyMap]) -> np.ndarray:
    """float32 (H, W) in [0, 1]: highest minus lowest score over same-size maps of one photo (0 = they agree)."""
    if not maps:
        raise SafelandError("disagreement needs at least one safety map")
    if any(m.shape != maps[0].shape for m in maps):
        raise SafelandError(f"disagreement needs maps of one size, got {[m.shape for m in maps]}")
    scores = [np.asarray(m.score, np.float32) for m in maps]
    return (np.maximum.reduce(scores) - np.minimum.reduce(scores)).astype(np.float32)


def refuse_where(smap: SafetyMap, mask: np.ndarray) -> SafetyMap:
    """A copy of `smap` whose pixels under `mask` (bool (H, W)) are unknown: rank 255, confidence 0, score 0.

    Unknown pixels count as unsafe in every landing rule (`safeland.landing`), so no site touches them.
    """
    mask = np.asarray(mask, bool)
    if mask.shape != smap.shape:
        raise SafelandError(f"refusal mask shape {mask.shape} differs from the map's {smap.shape}")
    ranks = None if smap.ranks is None else np.where(mask, IGNORE, smap.ranks).astype(np.uint8)
    conf = np.ones(smap.shape, np.float32) if smap.confidence is None else smap.confidence
    return SafetyMap(score=np.where(mask, 0.0, smap.score).astype(np.float32), ranks=ranks,
                     confidence=np.where(mask, 0.0, conf).astype(np.float32), levels=smap.levels)


def merge_cautious(maps: list[SafetyMap]) -> SafetyMap:
    """Pixel-wise most pessimistic of same-size maps: lowest rank, confidence and score.

    A pixel of the result passes a landing rule "rank >= R and confidence >= C" only if it passes it in every
    input map. Unknown ranks (255) stay unknown (they count as unsafe in selection anyway).
    """
    if not maps:
        raise SafelandError("merge_cautious needs at least one safety map")
    shape = maps[0].shape
    if any(m.shape != shape for m in maps):
        raise SafelandError(f"merge_cautious needs maps of one size, got {[m.shape for m in maps]}")
    score = np.minimum.reduce([np.asarray(m.score, np.float32) for m in maps])
    ranks = None
    if all(m.ranks is not None for m in maps):
        rr = [np.asarray(m.ranks, np.uint8) for m in maps]
        unknown = np.logical_or.reduce([r == IGNORE for r in rr])
        ranks = np.where(unknown, IGNORE, np.minimum.reduce(rr)).astype(np.uint8)
    confs = [m.confidence for m in maps if m.confidence is not None]
    conf = np.minimum.reduce([np.asarray(c, np.float32) for c in confs]) if confs else None
    return SafetyMap(score=score, ranks=ranks, confidence=conf, levels=maps[0].levels)
