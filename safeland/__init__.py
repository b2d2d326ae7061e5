"""safeland: graded safety maps and ranked landing sites for UAVs.

Importing the package is cheap: submodules (torch models, trackers, onnxruntime) load on first use, so
`safeland.labels.to_ranks(...)` works after a plain `import safeland`. The curated API below is what later
releases keep stable.
"""

import importlib

__version__ = "0.1.0"

from safeland.errors import SafelandError
from safeland.types import Camera, LandingSite, SafetyMap

_SUBMODULES = {
    "cues", "datasets", "demo", "egomotion", "export", "forecast", "inference", "io", "labels", "landing",
    "metrics", "models", "sim", "track", "train", "evaluate", "viz",
}

__all__ = ["__version__", "SafelandError", "Camera", "LandingSite", "SafetyMap", *sorted(_SUBMODULES)]


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f"safeland.{name}")
    raise AttributeError(f"module 'safeland' has no attribute {name!r}")
