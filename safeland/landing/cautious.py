"""Landing sites on the cautious map with the finer passes run only where they decide the sites.

    from safeland.landing import LandingSpec, select_sites_cautious
    res = select_sites_cautious(predictor.cautious_passes(rgb, zooms=(1, 2)), spec)
    res.selection          # == select_sites(predictor.predict_cautious(rgb, (1, 2)), spec): same sites, same refusal
    res.map                # the map they were chosen on: the full merge wherever the sites read it
    res.tiles_run, res.tiles_total, res.rounds

Why the answer equals selection on the full cautious merge F (the 1x map merged with the whole 2x pass).
`CautiousPasses` gives a map C that equals F bit for bit on the pixels in `exact` and is the 1x map
elsewhere, so C >= F everywhere (the merge only lowers rank, score and confidence). On the nadir path of
`select_sites` every term of a centre p's sort key can then only drop from C to F:
- landable(F) is a subset of landable(C), so clearance_F(p) <= clearance_C(p) and fewer centres are feasible;
- the clearance term is increasing in the clearance; the safety term is a mean of scores (non-negative
  weights), so it can only drop; the nadir term does not read the map; emergency tiering can only go up.
So key_F(p) <= key_C(p) for every p. A site's key and every number reported about it read only the pixels
of its *dependency disc*: the pixel centres within max(r, d) of its centre, d = its clearance + 0.5 = the
distance to the nearest non-landable pixel centre (or the image border) on C; on F that nearest one is no
farther, so it lies in the disc too. (The safety term and the footprint statistics read the footprint
disc, radius r; the clearance term reads up to 2r + 0.5, the reported clearance up to d; the emergency
tier up to r + 0.5.) If every selected site's disc lies in `exact`, its key is the same on C and F, and the
greedy NMS of `select_sites` picks the same sites on F: at each step the site chosen on C has the highest
key there, every other unsuppressed centre has key_F <= key_C <= that key, and one before it in row-major
order with an equal key_F would have had key_C >= it and been chosen first; suppression depends only on
the chosen centres. If C runs out of feasible centres, so does F. A refusal reads the whole landable mask
(largest safe disc), so it is only accepted once every landable pixel of C is exact, when
landable(C) = landable(F).

The loop: select on C (at first the 1x map with the tiles of a cheap guess run: the sites of the 1x map
shrunk to a 256 px short side; a guess only decides which tiles run first), grow `exact` over the selected sites' dependency discs
(or, for a refusal, over the landable pixels), and repeat until that asks for nothing new. While the
sites' keys are not settled it grows `exact` only over the discs their keys read (radius max(r, min(d,
2r + 0.5)) + 1): the 1x map's clearances are often several times those of the full merge, and a whole
tile becomes exact at once, so the reported clearance usually needs no further tile. It ends: every
round runs at least one new tile, and with every tile run C = F.

Not covered by the argument, and so not exact in this sense: the selection's whole-map summaries
`landable_fraction` and `largest_safe_radius_*` (of a selection with sites) describe C, and are upper
bounds of F's. Pitched cameras (the rectified ground raster reads resampled pixels) take the landable-tiles
rule instead (`--zoom-tiles needed`), which is exact for them too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from safeland.errors import SafelandError
from safeland.landing import geometry as geo
from safeland.landing.selection import SiteSelection, landable_mask, select_sites
from safeland.landing.spec import LandingSpec, is_pitched
from safeland.types import SafetyMap


@dataclass
class CautiousSelection:
    """`select_sites_cautious`'s answer: the selection, the map it was made on and what it cost."""

    selection: SiteSelection
    map: SafetyMap        # the full cautious merge on `exact` (every pixel the sites read), the 1x map elsewhere
    first: SafetyMap      # the 1x map
    exact: np.ndarray     # bool (H, W)
    tiles_run: int        # finer-pass tiles run
    tiles_total: int      # finer-pass tiles of the full computation
    rounds: int           # select_sites calls


def selects_in_image(spec: LandingSpec, shape: tuple[int, int]) -> bool:
    """True when `select_sites` runs on the map itself (nadir camera, a plain scale or pixels), not on a
    rectified ground raster."""
    cam = geo.camera_for_shape(spec.camera, shape) if spec.camera is not None else None
    return not is_pitched(cam)


def dependency_region(selection: SiteSelection, shape: tuple[int, int], key_only: bool = False) -> np.ndarray:
    """bool (H, W): the pixels the selected sites' keys and reported numbers read on the in-image path (see
    the module docstring): for each site the pixel centres within max(radius, clearance + 0.5) + 1 px of its
    centre (1 px spare). key_only: only what the sort key reads (the clearance capped at 2 radii)."""
    h, w = shape
    region = np.zeros(shape, bool)
    for s in selection.sites:
        cx, cy = s.center_px
        d = float(s.clearance_px) + 0.5
        if key_only:
            d = min(d, 2.0 * float(s.radius_px) + 0.5)
        rad = max(float(s.radius_px), d) + 1.0
        y0, y1 = max(0, int(math.floor(cy - rad))), min(h, int(math.ceil(cy + rad)) + 1)
        x0, x1 = max(0, int(math.floor(cx - rad))), min(w, int(math.ceil(cx + rad)) + 1)
        ys, xs = np.ogrid[y0:y1, x0:x1]
        region[y0:y1, x0:x1] |= (xs - cx) ** 2 + (ys - cy) ** 2 <= rad * rad
    return region


def select_sites_cautious(passes, spec: LandingSpec, max_rounds: int | None = None) -> CautiousSelection:
    """`select_sites` on the cautious merge of `passes` (`Predictor.cautious_passes`), with the finer passes
    run only on the tiles the chosen sites (or a refusal) read. The sites and the refusal equal those of
    `select_sites(predictor.predict_cautious(rgb, zooms), spec)` (module docstring).

    max_rounds: stop after this many selections even if not proven exact (tests only; None = until exact).
    """
    shape = passes.shape
    rounds = 0
    if not selects_in_image(spec, shape):
        passes.require_needed(landable_mask(passes.first, spec))  # grown by the pixels the raster reads
    else:
        guess = _coarse_guess(passes.first, spec)
        if guess is not None:
            passes.require(guess)
    while True:
        current = passes.merged()
        selection = select_sites(current, spec)
        rounds += 1
        if not selects_in_image(spec, shape):
            break
        if selection.sites:
            region = dependency_region(selection, shape)
        else:  # a refusal's numbers (largest safe disc, landable share) read the whole landable mask
            region = landable_mask(current, spec)
        if not (region & ~passes.exact).any() or (max_rounds is not None and rounds >= max_rounds):
            break
        if selection.sites:  # settle where the sites are before their (farther-reaching) reported clearance
            key_region = dependency_region(selection, shape, key_only=True)
            if (key_region & ~passes.exact).any():
                region = key_region
        passes.require(region)
    return CautiousSelection(selection=selection, map=current, first=passes.first, exact=passes.exact,
                             tiles_run=passes.tiles_run, tiles_total=passes.tiles_total, rounds=rounds)


COARSE_SHORT_PX = 256  # the first guess of where the sites are is made on the 1x map shrunk to this short side


def _coarse_guess(first: SafetyMap, spec: LandingSpec) -> np.ndarray | None:
    """Where the sites probably are, cheaply: the sites of the 1x map shrunk (landable = every pixel under
    a coarse one landable), their keys' discs scaled back and grown by a coarse pixel. Only a guess of
    which tiles to run first (the loop proves the answer); None when the map is small already."""
    from dataclasses import replace

    from safeland.landing.spec import MIN_FOOTPRINT_PX

    h, w = first.shape
    f = min(h, w) // COARSE_SHORT_PX
    gsd = spec.gsd_m
    disc_px = (spec.footprint_px + (2.0 * spec.margin_m / gsd if gsd else 0.0)) if spec.footprint_px is not None \
        else (spec.footprint_m + 2.0 * spec.margin_m) / gsd if gsd is not None else None
    if disc_px is not None:  # the shrunk disc keeps LandingSpec's least pixels across (MIN_FOOTPRINT_PX)
        f = min(f, int(disc_px // MIN_FOOTPRINT_PX))
    if f < 2:
        return None
    hs, ws = h // f, w // f
    land = cv2.resize(landable_mask(first, spec).astype(np.uint8) * 255, (ws, hs), interpolation=cv2.INTER_AREA)
    small = SafetyMap(score=cv2.resize(np.asarray(first.score, np.float32), (ws, hs), interpolation=cv2.INTER_AREA),
                      ranks=np.where(land == 255, 4, 0).astype(np.uint8), confidence=None, levels=5)
    scaled = {"footprint_px": spec.footprint_px / f} if spec.footprint_px is not None else \
        {"gsd_m": spec.gsd_m * f} if spec.gsd_m is not None else {}  # a camera is rescaled by select_sites
    try:
        coarse_spec = replace(spec, mode="threshold", min_rank=4, min_confidence=0.0, **scaled)
    except SafelandError:  # the shrunk scale is beyond LandingSpec's ranges: start without a guess
        return None
    coarse = select_sites(small, coarse_spec)
    if not coarse.sites:
        return None
    sx, sy = w / ws, h / hs
    region = np.zeros(first.shape, bool)
    for site in coarse.sites:
        cx, cy = (site.center_px[0] + 0.5) * sx - 0.5, (site.center_px[1] + 0.5) * sy - 0.5
        r = float(site.radius_px) * sx
        rad = max(r, min((float(site.clearance_px) + 0.5) * sx, 2.0 * r + 0.5)) + 2.0 * max(sx, sy)
        y0, y1 = max(0, int(cy - rad)), min(h, int(cy + rad) + 2)
        x0, x1 = max(0, int(cx - rad)), min(w, int(cx + rad) + 2)
        ys, xs = np.ogrid[y0:y1, x0:x1]
        region[y0:y1, x0:x1] |= (xs - cx) ** 2 + (ys - cy) ** 2 <= rad * rad
    return region


# How the finer passes of a landing map are run: only on the tiles the chosen sites read ("sites", exact: the
# module docstring), on every tile holding a pixel landable on the 1x map ("needed"), or everywhere ("all").
ZOOM_TILES = ("sites", "needed", "all")


def spec_gsd_m(spec: LandingSpec) -> float | None:
    """The ground resolution at the centre of the photo a spec describes (its `gsd_m`, or its camera's), or None."""
    if spec.gsd_m is not None:
        return float(spec.gsd_m)
    cam = spec.camera
    if cam is not None and cam.altitude_m is not None:
        return float(cam.gsd_m())
    return None


def landing_map_predictor(predictor, zooms, spec, zoom_tiles: str = "sites", max_disagreement: float | None = None,
                          views: tuple = (), members: tuple = (), ground_known: bool = True):
    """`f(rgb, dfi=None) -> (1x map, map the sites are chosen on, their SiteSelection or None)`: the maps a
    landing decision is made on, as `safeland map --sites` and `evaluate-landing` make them.

    The spec's ground resolution (its `gsd_m` or its camera's altitude) is given to the predictor, which
    resamples the photo to the model's working resolution (`Predictor.at_ground`); on a photo coarser than the
    model resolves the selection is refused with the reason in numbers (`Predictor.ground_refusal`).

    Args:
        predictor: a `safeland.static.predictor.Predictor`.
        zooms: working-resolution factors of the cautious merge (`Predictor.predict_cautious`).
        spec: the LandingSpec, or `f((H, W)) -> LandingSpec` when it depends on the photo's size (the camera).
        zoom_tiles: where the finer passes run (`ZOOM_TILES`). The selection is made here with "sites" only
            (it decides which tiles run), and wherever the ground is too coarse; otherwise it is None and the
            caller selects on the map.
        max_disagreement, views, members: the disagreement refusal of `Predictor.predict_checked` (members:
            the other models of an ensemble); its finer passes run on the "needed" tiles under "sites" (the
            refusal changes the 1x map the site loop would start from, so the two are not combined).
        ground_known: the spec's ground resolution is the photo's own (given, or from its camera); False when it
            is only an assumption made for the footprint: the model then keeps its short-side rule and no
            ground-resolution refusal is made.
    """
    if members and max_disagreement is None:
        raise SafelandError("ensemble members are compared by the disagreement check: give max_disagreement too")
    if zoom_tiles not in ZOOM_TILES:
        raise SafelandError(f"zoom_tiles must be one of {', '.join(ZOOM_TILES)}; got {zoom_tiles!r}")
    spec_for = spec if callable(spec) else (lambda shape: spec)
    needed = (lambda m: landable_mask(m, spec_for(m.shape))) if zoom_tiles != "all" else None
    decide = _maps_for(predictor, zooms, spec_for, zoom_tiles, max_disagreement, views, members, needed)

    def grounded(rgb, dfi=None):
        s = spec_for(rgb.shape[:2])
        gsd = spec_gsd_m(s) if ground_known else None
        at = getattr(predictor, "at_ground", None)  # stand-ins of a Predictor may not know ground resolutions
        first, landing_map, selection = decide(predictor if gsd is None or at is None else at(gsd), rgb, dfi)
        reason = getattr(predictor, "ground_refusal", lambda g: None)(gsd)
        if reason is not None:
            selection = replace(selection or select_sites(landing_map, s), sites=[], refusal=reason)
        return first, landing_map, selection
    return grounded


def _maps_for(predictor, zooms, spec_for, zoom_tiles, max_disagreement, views, members, needed):
    """`f(predictor, rgb, dfi) -> (1x map, landing map, selection or None)` for the options of
    `landing_map_predictor` (the predictor is passed per photo: it may be one at the photo's ground resolution)."""
    if max_disagreement is not None:
        def checked(p, rgb, dfi=None):
            return (*p.predict_checked(rgb, dfi, zooms, views=views, max_disagreement=max_disagreement,
                                       needed=needed, members=members), None)
        return checked
    if zooms == (1.0,):
        def one(p, rgb, dfi=None):
            m = p.predict(rgb, dfi)
            return m, m, None
        return one
    if zoom_tiles == "sites" and 1.0 in zooms:
        def by_sites(p, rgb, dfi=None):
            res = select_sites_cautious(p.cautious_passes(rgb, dfi, zooms), spec_for(rgb.shape[:2]))
            return res.first, res.map, res.selection
        return by_sites

    def by_tiles(p, rgb, dfi=None):
        return (*p.predict_with_cautious(rgb, dfi, zooms, needed=needed), None)
    return by_tiles
