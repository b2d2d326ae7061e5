"""Landing decisions: where to land on a safety map, how sure, and why not elsewhere.

Stable API: `select_sites` (SafetyMap + camera -> `SiteSelection` of ranked `safeland.types.LandingSite`s or a
refusal) and `evaluate_landing` (the landing-safety benchmark). See docs/landing.md.
"""

from safeland.landing.selection import DEFAULT_WEIGHTS, MODES, SiteSelection, select_sites

__all__ = ["DEFAULT_WEIGHTS", "MODES", "SiteSelection", "select_sites", "evaluate_landing", "judge_site"]


def __getattr__(name):  # the benchmark pulls in tqdm and dataset code: load it only when asked
    if name in ("evaluate_landing", "judge_site"):
        from safeland.landing import benchmark
        return getattr(benchmark, name)
    raise AttributeError(name)
