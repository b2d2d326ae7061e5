"""The sites JSON document (schema `safeland/schemas/sites-v1.json`, described in docs/sites_schema.md)."""

from __future__ import annotations

import json

from safeland.errors import SafelandError
from safeland.landing.selection import SiteSelection
from safeland.types import Camera

SCHEMA_NAME = "safeland.sites"
SCHEMA_VERSION = 1


def sites_document(selection: SiteSelection, image_shape: tuple[int, int], camera: Camera | None,
                   source: str = "", zooms: tuple[float, ...] | None = None,
                   mavlink: dict | None = None, disagreement_check: dict | None = None) -> dict:
    """The versioned, JSON-ready document for one map's landing decision.

    Args:
        selection: the answer of `select_sites`.
        image_shape: (H, W) of the map the sites were chosen on (their pixel coordinates refer to it).
        camera: the camera used (its intrinsics at the map size), or None.
        source: where the map came from, e.g. the image stem.
        zooms: working-resolution factors of the cautious map, when one was used.
        mavlink: {"endpoint", "sent", ["landing_target"]} when the best site was offered over MAVLink.
        disagreement_check: {"max_disagreement", "views"} when the map's refusal on unfamiliar ground
            (`Predictor.predict_checked`) was used.
    """
    h, w = int(image_shape[0]), int(image_shape[1])
    cam = None
    if camera is not None:
        cam = {"fx_px": camera.fx_px, "fy_px": camera.fy_px, "cx_px": camera.cx_px, "cy_px": camera.cy_px,
               "altitude_m": camera.altitude_m, "pitch_deg": camera.pitch_deg}
    doc = {"schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "source": source,
           "image": {"width_px": w, "height_px": h}, "camera": cam, **selection.to_dict()}
    if zooms:
        doc["zooms"] = [float(z) for z in zooms]
    if mavlink is not None:
        doc["mavlink"] = mavlink
    if disagreement_check is not None:
        doc["disagreement_check"] = disagreement_check
    check_json_numbers(doc, f"the sites document of {source}" if source else "the sites document")
    return doc


def check_json_numbers(doc: dict, what: str) -> None:
    """Raise a SafelandError if `doc` holds a number JSON cannot write (infinity, NaN; Python's `json` would
    write `Infinity` / `NaN`, which no strict reader accepts). `LandingSpec` and `Camera` keep such numbers out;
    this is the last line of defence before the file is written."""
    try:
        json.dumps(doc, allow_nan=False)
    except ValueError:
        raise SafelandError(f"{what} holds an infinite or NaN number, which JSON cannot write; check the camera "
                            "and footprint values (nothing was written)") from None
