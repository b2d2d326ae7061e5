"""The landing-site picture for people: the photo with its safety ranks tinted, each site's footprint outlined
with its rank and score, and the refusal written on it when there is no site."""

from __future__ import annotations

import cv2
import numpy as np

from safeland.landing.geometry import circle_points
from safeland.landing.selection import ranks_on_five_levels
from safeland.viz import overlay, rank_palette


def draw_sites(image_rgb: np.ndarray, safety_map, selection) -> np.ndarray:
    """Overlay for people: safety ranks tinted on the image, footprints outlined, rank and score written.

    Args:
        image_rgb: uint8 (H, W, 3) photo; the map may have another size (it is resized to the photo).
        safety_map: the SafetyMap the sites were chosen on.
        selection: the `landing.SiteSelection` (#1 outlined white, the others yellow; a refusal is written on
            the picture).

    Returns:
        uint8 (H, W, 3) picture.
    """
    h, w = image_rgb.shape[:2]
    mh, mw = safety_map.shape
    ranks = ranks_on_five_levels(safety_map)
    colour = rank_palette(ranks, levels=5)
    if (mh, mw) != (h, w):
        colour = cv2.resize(colour, (w, h), interpolation=cv2.INTER_NEAREST)
    out = np.ascontiguousarray(overlay(image_rgb, colour, alpha=0.35))
    sx, sy = w / mw, h / mh
    thick = max(2, int(round(min(h, w) / 300)))
    font = max(0.5, min(h, w) / 900)
    for i, site in enumerate(selection.sites):
        col = (255, 255, 255) if i == 0 else (255, 255, 0)
        if site.ellipse_px is not None and site.ellipse_center_px is not None:
            a, b, ang = site.ellipse_px
            t = np.radians(ang)
            pts = circle_points((0.0, 0.0), 1.0, 96)
            ex = site.ellipse_center_px[0] + a * pts[:, 0] * np.cos(t) - b * pts[:, 1] * np.sin(t)
            ey = site.ellipse_center_px[1] + a * pts[:, 0] * np.sin(t) + b * pts[:, 1] * np.cos(t)
            poly = np.c_[ex * sx, ey * sy]
        else:
            poly = circle_points(site.center_px, site.radius_px, 96) * [sx, sy]
        cv2.polylines(out, [np.round(poly).astype(np.int32)], True, (0, 0, 0), thick + 2, cv2.LINE_AA)
        cv2.polylines(out, [np.round(poly).astype(np.int32)], True, col, thick, cv2.LINE_AA)
        cx, cy = int(round(site.center_px[0] * sx)), int(round(site.center_px[1] * sy))
        cv2.drawMarker(out, (cx, cy), col, cv2.MARKER_CROSS, 4 * thick, thick)
        label = f"#{i + 1} {site.score:.2f}"
        org = (cx + 3 * thick, cy - 3 * thick)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0), thick + 2, cv2.LINE_AA)
        cv2.putText(out, label, org, cv2.FONT_HERSHEY_SIMPLEX, font, col, thick, cv2.LINE_AA)
    if selection.refusal:
        text = "NO SITE: " + selection.refusal
        # Wrap the reason so it stays on the picture.
        max_chars = max(20, int(w / (font * 20)))
        lines = [text[i:i + max_chars] for i in range(0, len(text), max_chars)]
        for j, line in enumerate(lines):
            org = (10, int(30 * font * (j + 1.2)))
            cv2.putText(out, line, org, cv2.FONT_HERSHEY_SIMPLEX, font, (0, 0, 0), thick + 2, cv2.LINE_AA)
            cv2.putText(out, line, org, cv2.FONT_HERSHEY_SIMPLEX, font, (255, 64, 64), thick, cv2.LINE_AA)
    return out
