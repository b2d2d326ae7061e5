"""`safeland map --sites`: landing-site options and outputs (sites JSON, overlay PNG, MAVLink).

The `map` command (safeland/cli/map.py) calls `add_site_arguments(parser)` when it builds its parser and
`handle_sites(args, image_rgb, safety_map, out_dir, stem)` after each map is made.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from safeland.cli.numbers import COUNT, FOV_DEG, FRACTION, NON_NEGATIVE, PITCH_DEG, POSITIVE, RANK
from safeland.errors import SafelandError

SCHEMA_NAME = "safeland.sites"
SCHEMA_VERSION = 1


def add_site_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the landing-site options to a parser (`--sites` switches them on)."""
    g = parser.add_argument_group("landing sites (with --sites)")
    g.add_argument("--sites", action="store_true",
                   help="choose landing sites: writes <stem>_sites.json and <stem>_sites.png")
    g.add_argument("--footprint-m", type=POSITIVE, default=None, metavar="D",
                   help="aircraft footprint diameter on the ground in metres, rotor tip to tip (default 1.0 when "
                        "a ground scale is known)")
    g.add_argument("--footprint-px", type=POSITIVE, default=None, metavar="D",
                   help="footprint diameter in image pixels, instead of --footprint-m (nadir images)")
    g.add_argument("--margin-m", type=NON_NEGATIVE, default=0.5, metavar="M",
                   help="extra clearance on every side of the footprint, metres (default 0.5; needs a scale)")
    g.add_argument("--altitude-m", type=POSITIVE, default=None, metavar="H", help="camera height above the ground, m")
    g.add_argument("--fov-deg", type=FOV_DEG, default=None, metavar="DEG", help="camera horizontal field of view")
    g.add_argument("--gsd-m", type=POSITIVE, default=None, metavar="M",
                   help="ground sampling distance of a nadir image, metres per pixel")
    g.add_argument("--pitch-deg", type=PITCH_DEG, default=0.0, metavar="DEG",
                   help="camera pitch from nadir towards forward (0 = straight down; needs --altitude-m and "
                        "--fov-deg)")
    g.add_argument("--mode", choices=("nominal", "emergency", "threshold"), default="nominal",
                   help="nominal: safe / very safe only; emergency: moderately safe allowed, ranked lower; "
                        "threshold: ranks >= --min-rank")
    g.add_argument("--min-rank", type=RANK, default=None, metavar="R", help="lowest landable rank 0..4 (threshold)")
    g.add_argument("--min-confidence", type=FRACTION, default=0.5, metavar="C",
                   help="pixels with model confidence below C count as unsafe (default 0.5)")
    g.add_argument("--top-k", type=COUNT, default=3, metavar="K", help="number of distinct sites (default 3)")
    g.add_argument("--zooms", default="1,2", metavar="Z[,Z...]",
                   help="sites are chosen on the most cautious merge of the model's maps at these working-"
                        "resolution factors (default 1,2; 1 = the written map only); see docs/landing.md")
    g.add_argument("--mavlink", default=None, metavar="udpout:HOST:PORT",
                   help="send the best site as a MAVLink LANDING_TARGET (needs safeland[mavlink])")


def parse_zooms(text: str) -> tuple[float, ...]:
    """--zooms "1,2" -> (1.0, 2.0): working-resolution factors in (0, 8]."""
    from safeland.inference import check_zooms

    try:
        zs = tuple(float(t) for t in str(text).split(","))
    except ValueError:
        raise SafelandError(f"--zooms must be comma-separated numbers such as 1,2; got {text!r}") from None
    return check_zooms(zs)


def camera_from_args(args, width_px: int, height_px: int):
    """Camera from --altitude-m / --fov-deg / --gsd-m / --pitch-deg, or None when nothing describes it."""
    from safeland.types import Camera

    alt, fov, gsd, pitch = args.altitude_m, args.fov_deg, args.gsd_m, float(args.pitch_deg or 0.0)
    if alt is not None and not (alt > 0 and math.isfinite(alt)):
        raise SafelandError(f"--altitude-m must be a positive number of metres, got {alt}")
    if gsd is not None:
        if fov is not None:
            raise SafelandError("give either --gsd-m or --fov-deg (with --altitude-m), not both")
        if pitch:
            raise SafelandError("--gsd-m describes a nadir camera; with --pitch-deg give --altitude-m and --fov-deg")
        # With an altitude the camera is fully known (f = altitude / gsd); without, only the scale is.
        return Camera.from_gsd(width_px, height_px, gsd, altitude_m=alt) if alt is not None else None
    if fov is not None:
        return Camera.from_fov(width_px, height_px, fov, altitude_m=alt, pitch_deg=pitch)
    if alt is not None or pitch:
        raise SafelandError("--altitude-m and --pitch-deg need --fov-deg (the camera's horizontal field of view)")
    return None


def selection_from_args(args, safety_map, camera):
    """Run `select_sites` with the CLI options (footprint default: 1.0 m when a ground scale is known)."""
    from safeland.landing import select_sites

    metric = args.gsd_m is not None or (camera is not None and camera.altitude_m is not None)
    footprint_m, footprint_px = args.footprint_m, args.footprint_px
    if footprint_m is not None and footprint_px is not None:
        raise SafelandError("give either --footprint-m or --footprint-px, not both")
    if footprint_m is None and footprint_px is None:
        if not metric:
            raise SafelandError("--sites needs the footprint size: pass --footprint-px, or a ground scale "
                                "(--gsd-m, or --altitude-m with --fov-deg) and --footprint-m")
        footprint_m = 1.0
    margin_m = args.margin_m if metric else 0.0  # without a scale the margin belongs in --footprint-px
    return select_sites(safety_map, camera=camera, footprint_m=footprint_m, footprint_px=footprint_px,
                        margin_m=margin_m, mode=args.mode, min_rank=args.min_rank,
                        min_confidence=args.min_confidence, top_k=args.top_k,
                        gsd_m=args.gsd_m if (camera is None or camera.altitude_m is None) else None)


def sites_document(selection, image_shape: tuple[int, int], camera, source: str = "") -> dict:
    """The versioned JSON document (schema safeland/schemas/sites-v1.json)."""
    h, w = int(image_shape[0]), int(image_shape[1])
    cam = None
    if camera is not None:
        cam = {"fx_px": camera.fx_px, "fy_px": camera.fy_px, "cx_px": camera.cx_px, "cy_px": camera.cy_px,
               "altitude_m": camera.altitude_m, "pitch_deg": camera.pitch_deg}
    return {"schema": SCHEMA_NAME, "version": SCHEMA_VERSION, "source": source,
            "image": {"width_px": w, "height_px": h}, "camera": cam, **selection.to_dict()}


def draw_sites(image_rgb: np.ndarray, safety_map, selection) -> np.ndarray:
    """Overlay for people: safety ranks tinted on the image, footprints outlined, rank and score written.

    Args:
        image_rgb: uint8 (H, W, 3) photo; the map may have another size (it is resized to the photo).
        safety_map: the SafetyMap the sites were chosen on.
        selection: the SiteSelection.

    Returns:
        uint8 (H, W, 3) picture.
    """
    import cv2

    from safeland import viz
    from safeland.landing.geometry import circle_points
    from safeland.landing.selection import ranks_on_five_levels

    h, w = image_rgb.shape[:2]
    mh, mw = safety_map.shape
    ranks = ranks_on_five_levels(safety_map)
    colour = viz.rank_palette(ranks, levels=5)
    if (mh, mw) != (h, w):
        colour = cv2.resize(colour, (w, h), interpolation=cv2.INTER_NEAREST)
    out = np.ascontiguousarray(viz.overlay(image_rgb, colour, alpha=0.35))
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


MAVLINK_NEEDS_CAMERA = ("--mavlink needs the camera intrinsics: pass --fov-deg (and --altitude-m), "
                        "or --gsd-m with --altitude-m")


def check_site_arguments(args, width_px: int, height_px: int) -> None:
    """Raise the SafelandError that `handle_sites` would raise for these options, before any map is made.

    It is a dry run of the same code on a small, uniformly safe map with the first image's aspect ratio, so
    a bad option stops `map --sites` before it writes anything (whether an option is valid depends neither
    on what the model predicts nor on the map's size; a full-size dry run would cost seconds on 12 MP).
    """
    from safeland.types import SafetyMap

    parse_zooms(args.zooms)
    w = 64
    h = max(1, round(w * height_px / max(width_px, 1)))
    camera = camera_from_args(args, w, h)
    ranks = np.full((h, w), 3, np.uint8)
    selection_from_args(args, SafetyMap(score=np.full(ranks.shape, 0.75, np.float32), ranks=ranks,
                                        confidence=np.ones(ranks.shape, np.float32)), camera)
    if args.mavlink:
        from safeland.mavlink import parse_endpoint

        parse_endpoint(args.mavlink)
        if camera is None:
            raise SafelandError(MAVLINK_NEEDS_CAMERA)
        import importlib.util

        if importlib.util.find_spec("pymavlink") is None:
            from safeland.errors import missing_extra

            raise missing_extra("pymavlink", "mavlink")


def handle_sites(args, image_rgb: np.ndarray, safety_map, out_dir, stem: str) -> None:
    """Choose sites for one image and write `<stem>_sites.json` and `<stem>_sites.png` in `out_dir`.

    Does nothing unless `args.sites`. Sends the best site over MAVLink when `args.mavlink` is set (a refusal
    sends nothing). Raises SafelandError for inconsistent options.
    """
    if not getattr(args, "sites", False):
        return
    from safeland.io import write_json, write_png

    mh, mw = safety_map.shape
    camera = camera_from_args(args, mw, mh)
    selection = selection_from_args(args, safety_map, camera)
    out_dir = Path(out_dir)
    doc = sites_document(selection, (mh, mw), camera, source=str(stem))
    if getattr(args, "zooms", None):
        doc["zooms"] = list(parse_zooms(args.zooms))
    if args.mavlink:
        from safeland.mavlink import send_landing_target
        if camera is None:
            raise SafelandError(MAVLINK_NEEDS_CAMERA)
        doc["mavlink"] = {"endpoint": args.mavlink, "sent": False}
        if selection.best is not None:
            fields = send_landing_target(args.mavlink, selection.best, camera)
            doc["mavlink"] = {"endpoint": args.mavlink, "sent": True,
                              "landing_target": {k: (round(v, 6) if isinstance(v, float) else v)
                                                 for k, v in fields.items()}}
    write_json(out_dir / f"{stem}_sites.json", doc)
    write_png(out_dir / f"{stem}_sites.png", draw_sites(image_rgb, safety_map, selection))
