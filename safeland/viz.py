"""Pictures of safety maps: palettes, heat maps, overlays and side-by-side panels.

All functions take numpy arrays and return uint8 RGB (H, W, 3) images; write them with `safeland.io.write_png`.
"""

from __future__ import annotations

import cv2
import numpy as np


# Ch. 4 palette: VU red, U brown, MS orange, S cyan, VS green.
RANK_COLORS = np.array(
    [[220, 30, 30], [140, 80, 30], [255, 165, 0], [0, 210, 230], [30, 190, 60]], dtype=np.uint8
)
IGNORE_COLOR = np.array([60, 60, 60], dtype=np.uint8)  # ignored / unknown pixels: dark grey


def rank_palette(ranks: np.ndarray, levels: int = 5) -> np.ndarray:
    """Colour a rank map with the 5-colour palette.

    Args:
        ranks: uint8 (H, W) ranks 0..levels-1; 255 = ignored (dark grey). With levels=3 the grades 0/1/2
            are shown as very unsafe / moderately safe / very safe.
    """
    ranks = np.asarray(ranks)
    lut = np.tile(IGNORE_COLOR, (256, 1))
    if levels == 5:
        lut[:5] = RANK_COLORS
    elif levels == 3:
        lut[:3] = RANK_COLORS[[0, 2, 4]]
    else:
        raise ValueError(f"levels must be 3 or 5, got {levels}")
    ranks = ranks.astype(np.uint8)
    if ranks.ndim == 2 and ranks.size:  # cv2.LUT: the same colours, ~4x faster than numpy's gather
        return cv2.LUT(cv2.merge([ranks, ranks, ranks]), lut.reshape(256, 1, 3))
    return lut[ranks]


def score_gray(score: np.ndarray) -> np.ndarray:
    """Grayscale picture of a score map in [0, 1] (white = safe), as the thesis' 0..255 maps."""
    g = np.clip(np.nan_to_num(np.asarray(score, dtype=np.float32), nan=0.0), 0.0, 1.0)
    g = np.round(g * 255.0).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=2)


def score_heat(score: np.ndarray) -> np.ndarray:
    """HLS heat map of a score in [0, 1]: green (safe) through yellow to red (unsafe), as in Ch. 3."""
    s = np.clip(np.nan_to_num(np.asarray(score, dtype=np.float32), nan=0.0), 0.0, 1.0)
    hls = np.empty(s.shape + (3,), dtype=np.uint8)
    hls[..., 0] = np.round(s * 60.0).astype(np.uint8)  # OpenCV hue is 0..180: 0 red, 30 yellow, 60 green
    hls[..., 1] = 128
    hls[..., 2] = 255
    return cv2.cvtColor(hls, cv2.COLOR_HLS2RGB)


def overlay(rgb: np.ndarray, colour: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """Blend a colour picture onto an RGB image of the same size; alpha = weight of the colour picture."""
    rgb = np.asarray(rgb, dtype=np.uint8)
    colour = np.asarray(colour, dtype=np.uint8)
    if rgb.shape != colour.shape:
        colour = cv2.resize(colour, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST)
    return cv2.addWeighted(colour, float(alpha), rgb, 1.0 - float(alpha), 0.0)


def draw_forecasts(image_rgb: np.ndarray, centres_px: np.ndarray, paths_px: np.ndarray) -> np.ndarray:
    """A copy of the picture with each agent's forecast drawn in white: a dot at its centre (N, 2) and its
    path (N, T, 2) in the picture's pixels (a path with T = 0 draws the dot only)."""
    out = np.ascontiguousarray(np.asarray(image_rgb, dtype=np.uint8).copy())
    for c, path in zip(np.asarray(centres_px, np.float64), np.asarray(paths_px, np.float64)):
        pts = np.round(np.vstack([c[None], path])).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [pts], False, (255, 255, 255), 2, cv2.LINE_AA)
        cv2.circle(out, (int(pts[0, 0, 0]), int(pts[0, 0, 1])), 4, (255, 255, 255), -1, cv2.LINE_AA)
    return out


def to_rgb(image: np.ndarray) -> np.ndarray:
    """Any (H, W) or (H, W, C) array as uint8 RGB for display: floats are taken as [0, 1], NaN as black."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        a = np.round(np.clip(np.nan_to_num(a.astype(np.float32), nan=0.0), 0.0, 1.0) * 255.0).astype(np.uint8)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    if a.shape[2] == 4:
        a = a[..., :3]
    return a


def panel(images: list[np.ndarray], titles: list[str] | None = None, height_px: int = 256) -> np.ndarray:
    """Side-by-side panel of pictures scaled to a common height, each with an optional title bar."""
    tiles = []
    for i, img in enumerate(images):
        img = to_rgb(img)
        w = max(1, round(img.shape[1] * height_px / img.shape[0]))
        tile = cv2.resize(img, (w, height_px), interpolation=cv2.INTER_AREA)
        if titles:
            bar = np.full((24, w, 3), 255, dtype=np.uint8)
            cv2.putText(bar, titles[i], (4, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
            tile = np.vstack([bar, tile])
        tiles.append(tile)
        tiles.append(np.full((tile.shape[0], 4, 3), 255, dtype=np.uint8))
    return np.hstack(tiles[:-1])


def legend(levels: int = 5) -> np.ndarray:
    """A small legend strip naming the rank colours."""
    names = ["very unsafe", "unsafe", "moderately safe", "safe", "very safe"]
    idx = [0, 1, 2, 3, 4] if levels == 5 else [0, 2, 4]
    strip = np.full((24, 130 * len(idx), 3), 255, dtype=np.uint8)
    for j, k in enumerate(idx):
        x = 130 * j
        strip[4:20, x + 4:x + 20] = RANK_COLORS[k]
        cv2.putText(strip, names[k], (x + 24, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


# one colour per detector class (RGB): person magenta, two-wheeler yellow, vehicle cyan, large vehicle blue
DETECTION_COLOURS = ((230, 40, 200), (250, 220, 30), (30, 220, 230), (40, 90, 250))


def draw_detections(image_rgb: np.ndarray, detections, labels: bool = True) -> np.ndarray:
    """Boxes of `supervision.Detections` drawn on a copy of an RGB image, coloured by class, with labels
    "name score" (and "#id" when the detections carry tracker ids)."""
    import supervision as sv

    out = np.ascontiguousarray(image_rgb.copy())
    if len(detections) == 0:
        return out
    palette = sv.ColorPalette([sv.Color(*c) for c in DETECTION_COLOURS])
    thickness = max(1, round(max(out.shape[:2]) / 500))
    out = sv.BoxAnnotator(color=palette, thickness=thickness, color_lookup=sv.ColorLookup.CLASS).annotate(out, detections)
    if labels:
        names = detections.data.get("class_name")
        text = []
        for k in range(len(detections)):
            t = str(names[k]) if names is not None else str(detections.class_id[k])
            if detections.tracker_id is not None:
                t = f"#{int(detections.tracker_id[k])} {t}"
            if detections.confidence is not None:
                t += f" {float(detections.confidence[k]):.2f}"
            text.append(t)
        out = sv.LabelAnnotator(color=palette, text_scale=0.25 * thickness, text_thickness=max(1, thickness - 1),
                                text_padding=2, color_lookup=sv.ColorLookup.CLASS).annotate(out, detections, labels=text)
    return out
