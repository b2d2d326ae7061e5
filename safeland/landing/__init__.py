"""Landing decisions: where to land on a safety map, how sure, and why not elsewhere.

Stable API: `LandingSpec` (footprint, margin, ground scale or camera, rule; checked once), `select_sites`
(SafetyMap + LandingSpec -> `SiteSelection` of ranked `safeland.types.LandingSite`s or a refusal),
`select_sites_cautious` (the sites on the cautious map, its finer passes run only where they
decide the sites), `landing_map_predictor` (photo -> the maps and sites of `map --sites` for zooms and
zoom tiles), `sites_document` (the sites JSON) and `evaluate_landing` (the landing-safety benchmark). See docs/landing.md.

May import: the base modules, `labels`, `models` and `static` (the photo chain before it). Never
`dynamic`, `training` or `cli`.
"""

from safeland.landing.cautious import ZOOM_TILES, CautiousSelection, landing_map_predictor, select_sites_cautious
from safeland.landing.report import sites_document
from safeland.landing.selection import SiteSelection, landable_mask, select_sites
from safeland.landing.spec import (DEFAULT_FOOTPRINT_M, DEFAULT_MARGIN_M, DEFAULT_WEIGHTS, MODES,
                                   LandingSpec)

__all__ = ["DEFAULT_FOOTPRINT_M", "DEFAULT_MARGIN_M", "DEFAULT_WEIGHTS", "MODES", "LandingSpec", "SiteSelection",
           "landable_mask", "CautiousSelection", "select_sites_cautious", "landing_map_predictor", "ZOOM_TILES",
           "select_sites", "sites_document", "evaluate_landing", "judge_site"]


def __getattr__(name):  # the benchmark pulls in tqdm and dataset code: load it only when asked
    if name in ("evaluate_landing", "judge_site"):
        from safeland.landing import benchmark
        return getattr(benchmark, name)
    raise AttributeError(name)
