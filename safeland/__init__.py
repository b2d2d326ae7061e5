"""safeland: graded safety maps and ranked landing sites for UAVs.

Importing the package is cheap: heavy modules (torch models, trackers, onnxruntime) are imported by
the functions that need them. The curated API below is what later releases keep stable.
"""

__version__ = "0.1.0"

from safeland.errors import SafelandError
from safeland.types import Camera, LandingSite, SafetyMap

__all__ = ["__version__", "SafelandError", "Camera", "LandingSite", "SafetyMap"]
