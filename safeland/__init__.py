"""safeland: graded safety maps and ranked landing sites for UAVs.

The public API, importable from here (each name loads its module on first use, so `import safeland` stays cheap
and imports neither torch nor the trackers):

    from safeland import Camera, LandingSpec, Predictor, read_image, select_sites
    rgb = read_image("photo.jpg")
    safety = Predictor.load("default").predict(rgb)                       # SafetyMap: ranks, score, confidence
    camera = Camera.from_fov(rgb.shape[1], rgb.shape[0], hfov_deg=70, altitude_m=40)
    choice = select_sites(safety, LandingSpec(camera=camera, footprint_m=1.5, margin_m=0.5))

The folders (docs/ARCHITECTURE.md): the base modules here (`types`, `errors`, `io`, `registry`, `metrics`,
`viz`); `labels/`, `sim/`, `models/`; the photo chain `static/` (photo -> safety map) and `landing/` (maps ->
sites); the video chain `dynamic/` (video -> agents -> corridors); `training/`; `cli/`. Every import points down
that list (tests/test_architecture.py). No library module imports this facade.
"""

import importlib

__version__ = "0.1.0"

from safeland.errors import SafelandError
from safeland.types import Camera, LandingSite, SafetyMap

# name -> the module that defines it
_API = {
    "read_image": "safeland.io",
    "to_ranks": "safeland.labels",
    "to_scores": "safeland.labels",
    "get_label_map": "safeland.labels",
    "load_model": "safeland.models",
    "dfi": "safeland.static.cues",
    "Predictor": "safeland.static.predictor",
    "merge_cautious": "safeland.static.merge",
    "map_photos": "safeland.static.mapping",
    "LandingSpec": "safeland.landing.spec",
    "select_sites": "safeland.landing.selection",
    "select_sites_cautious": "safeland.landing.cautious",
    "sites_document": "safeland.landing.report",
    "EgoMotion": "safeland.dynamic.egomotion",
    "CameraMotion": "safeland.dynamic.egomotion",
    "Detector": "safeland.dynamic.detect",
    "MultiObjectTracker": "safeland.dynamic.track",
    "load_forecaster": "safeland.dynamic.forecast",
    "DynamicSafety": "safeland.dynamic.corridors",
    "VideoSafety": "safeland.dynamic.video",
    "render_scene": "safeland.sim",
    "simulate_sequence": "safeland.sim",
    "load_config": "safeland.training.config",
    "train": "safeland.training.train",
}
_ALIASES = {"load_forecaster": "load_predictor"}  # the public name -> its name in the defining module
_SUBPACKAGES = {"cli", "demo", "dynamic", "errors", "io", "labels", "landing", "metrics", "models", "registry",
                "sim", "static", "training", "types", "viz"}

__all__ = ["__version__", "SafelandError", "Camera", "LandingSite", "SafetyMap", *_API]


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(_API[name]), _ALIASES.get(name, name))
        globals()[name] = value  # later look-ups skip this function
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f"safeland.{name}")
    raise AttributeError(f"module 'safeland' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API) | _SUBPACKAGES)
