"""`safeland map --sites`: landing-site options turned into a `LandingSpec`, and the files they write.

The `map` and `dynamic` commands call `add_site_arguments(parser)` when they build their parser and
`handle_sites(args, image_rgb, safety_map, out_dir, stem)` after each map is made. The policy (defaults,
checks, selection, the JSON document, the overlay) lives in `safeland.landing` and `safeland.viz`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from safeland.cli.numbers import COUNT, FOV_DEG, FRACTION, NON_NEGATIVE, PITCH_DEG, POSITIVE, RANK
from safeland.errors import SafelandError
from safeland.landing.cautious import ZOOM_TILES


def add_site_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the landing-site options to a parser (`--sites` switches them on)."""
    from safeland.landing.spec import DEFAULT_FOOTPRINT_M, DEFAULT_MARGIN_M

    g = parser.add_argument_group("landing sites (with --sites)")
    g.add_argument("--sites", action="store_true",
                   help="choose landing sites: writes <stem>_sites.json and the picture <stem>_sites.jpg (map; .png with "
                        "--pictures png, and in dynamic)")
    g.add_argument("--footprint-m", type=POSITIVE, default=None, metavar="D",
                   help=f"aircraft diameter on the ground in metres, rotor tip to tip (default {DEFAULT_FOOTPRINT_M} "
                        "when a ground scale is known); --margin-m is added on every side")
    g.add_argument("--footprint-px", type=POSITIVE, default=None, metavar="D",
                   help="aircraft diameter in image pixels, instead of --footprint-m (nadir images; without a "
                        "ground scale include the margin in it)")
    g.add_argument("--margin-m", type=NON_NEGATIVE, default=None, metavar="M",
                   help=f"clearance added on every side of the footprint, metres (default {DEFAULT_MARGIN_M} when a "
                        "ground scale is known, else 0)")
    g.add_argument("--altitude-m", type=POSITIVE, default=None, metavar="H", help="camera height above the ground, m")
    g.add_argument("--fov-deg", type=FOV_DEG, default=None, metavar="DEG", help="camera horizontal field of view")
    g.add_argument("--gsd-m", type=POSITIVE, default=None, metavar="M",
                   help="ground sampling distance of a nadir image, metres per pixel; the photos are mapped at the "
                        "model's working ground resolution (with or without --sites; docs/ground_scale.md)")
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
    add_zoom_tiles_argument(g)
    add_check_arguments(g)
    g.add_argument("--mavlink", default=None, metavar="udpout:HOST:PORT",
                   help="send the best site as a MAVLink LANDING_TARGET (needs safeland[mavlink])")


def add_zoom_tiles_argument(parser) -> None:
    """`--zoom-tiles sites|needed|all` (map --sites, evaluate-landing): where the finer --zooms passes run."""
    parser.add_argument("--zoom-tiles", choices=ZOOM_TILES, default="sites",
                        help="sites (default): the finer --zooms passes run only on the tiles the chosen sites "
                             "read, re-choosing until they lie there (same sites as all); needed: on every tile "
                             "holding a pixel landable on the 1x map; all: everywhere, as before. See "
                             "docs/landing.md")


def add_check_arguments(parser) -> None:
    """`--max-disagreement T --check-views V[,V...]` (map --sites, evaluate-landing): the refusal on
    unfamiliar ground (`Predictor.predict_checked`)."""
    parser.add_argument("--max-disagreement", type=FRACTION, default=None, metavar="T",
                        help="refuse pixels where the map and its --check-views disagree by more than T in score "
                             "(0..1, one rank = 0.25): the model does not know that ground (off by default)")
    parser.add_argument("--check-views", default="flip,0.5", metavar="V[,V...]",
                        help="views compared by --max-disagreement: flip (the mirrored photo) and/or working-"
                             "resolution factors such as 0.5, or none")
    parser.add_argument("--check-models", default=None, metavar="M[,M...]",
                        help="other models (checkpoints of the same kind, trained independently: an ensemble) "
                             "whose maps --max-disagreement also compares and merges cautiously (--max-disagreement "
                             "1 --check-views none: the merge of the models alone)")


def check_model_names(args) -> list[str]:
    """--check-models as a list of paths."""
    return [m.strip() for m in str(getattr(args, "check_models", None) or "").split(",") if m.strip()]


def disagreement_record(args) -> dict | None:
    """What the sites JSON and evaluate-landing record of the disagreement check (None when it is off)."""
    if getattr(args, "max_disagreement", None) is None:
        return None
    models = check_model_names(args)
    return {"max_disagreement": float(args.max_disagreement), "views": list(parse_views(args.check_views)),
            **({"models": models} if models else {})}


def check_members(args, ground_scale: float = 1.0) -> tuple:
    """The ensemble members of --check-models: loaded like --model, seeing photos at `ground_scale`."""
    from safeland.static.predictor import Predictor

    paths = check_model_names(args)
    if paths and args.max_disagreement is None:
        raise SafelandError("--check-models adds models to the disagreement check: give --max-disagreement T too "
                            "(1 merges their maps cautiously without refusing on the spread)")
    return tuple(Predictor.load(p, backend=getattr(args, "backend", "torch"), threads=getattr(args, "threads", None),
                                rank_threshold=getattr(args, "rank_threshold", None)).for_ground_scale(ground_scale)
                 for p in paths)


def parse_views(text: str) -> tuple:
    """--check-views "flip,0.5" -> ("flip", 0.5); "none" -> ()."""
    from safeland.static.predictor import check_views

    if str(text).strip() == "none":
        return ()
    views = []
    for t in str(text).split(","):
        t = t.strip()
        try:
            views.append(t if t == "flip" else float(t))
        except ValueError:
            raise SafelandError(f"--check-views must list flip and/or numbers such as 0.5, e.g. flip,0.5; "
                                f"got {text!r}") from None
    return check_views(views)


def site_map_predictor(args, predictor):
    """`map --sites`: `f(rgb, dfi) -> (1x map, (map the sites are chosen on, SiteSelection or None))` for the
    options (`safeland.landing.landing_map_predictor`; `handle_sites` selects when the selection is None)."""
    from safeland.landing import landing_map_predictor

    zooms = parse_zooms(args.zooms)
    zoom_tiles = getattr(args, "zoom_tiles", "sites")

    def spec_for(shape):
        if zoom_tiles != "sites":  # the landable mask reads the rule only, not the footprint or camera
            return spec_for_rule(args)
        return spec_from_args(args, camera_from_args(args, shape[1], shape[0]))

    both = landing_map_predictor(predictor, zooms, spec_for, zoom_tiles, args.max_disagreement,
                                 parse_views(args.check_views), check_members(args))

    def predict(rgb, dfi=None):
        first, site_map, selection = both(rgb, dfi)
        return first, (site_map, selection)
    return predict


def spec_for_rule(args):
    """A `LandingSpec` with the options' landing rule (mode, rank floor, confidence), for `landable_mask`."""
    from safeland.landing import LandingSpec
    from safeland.landing.spec import MIN_FOOTPRINT_PX

    return LandingSpec(footprint_px=MIN_FOOTPRINT_PX, mode=args.mode, min_rank=args.min_rank,
                       min_confidence=args.min_confidence, top_k=1)


def parse_zooms(text: str) -> tuple[float, ...]:
    """--zooms "1,2" -> (1.0, 2.0): working-resolution factors in (0, 8]."""
    from safeland.static.predictor import check_zooms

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


def spec_from_args(args, camera):
    """The `LandingSpec` the options describe (it checks itself; defaults are the library's)."""
    from safeland.landing import LandingSpec

    return LandingSpec(footprint_m=args.footprint_m, footprint_px=args.footprint_px, margin_m=args.margin_m,
                       gsd_m=args.gsd_m if (camera is None or camera.altitude_m is None) else None,
                       camera=camera, mode=args.mode, min_rank=args.min_rank, min_confidence=args.min_confidence,
                       top_k=args.top_k)


MAVLINK_NEEDS_CAMERA = ("--mavlink needs the camera intrinsics: pass --fov-deg (and --altitude-m), "
                        "or --gsd-m with --altitude-m")


def check_site_arguments(args, width_px: int, height_px: int) -> None:
    """Raise the SafelandError that `handle_sites` would raise for these options, before any map is made.

    The camera and the `LandingSpec` check themselves on construction, so building them with the first
    image's size stops `map --sites` before it writes anything.
    """
    parse_zooms(args.zooms)
    parse_views(args.check_views)
    camera = camera_from_args(args, width_px, height_px)
    spec_from_args(args, camera)
    if args.mavlink:
        from safeland.landing.mavlink import parse_endpoint

        parse_endpoint(args.mavlink)
        if camera is None:
            raise SafelandError(MAVLINK_NEEDS_CAMERA)
        import importlib.util

        if importlib.util.find_spec("pymavlink") is None:
            from safeland.errors import missing_extra

            raise missing_extra("pymavlink", "mavlink")


def handle_sites(args, image_rgb: np.ndarray, safety_map, out_dir, stem: str, selection=None,
                 pictures: str = "png") -> None:
    """Choose sites for one image and write `<stem>_sites.json` and the picture `<stem>_sites.<pictures>` ("jpg"
    or "png") in `out_dir`.

    Does nothing unless `args.sites`. `selection`: the sites already chosen on `safety_map` with these
    options (`site_map_predictor`), else they are chosen here. Sends the best site over MAVLink when
    `args.mavlink` is set (a refusal sends nothing). Raises SafelandError for inconsistent options.
    """
    if not getattr(args, "sites", False):
        return
    from safeland.io import write_json, write_picture
    from safeland.landing import select_sites, sites_document
    from safeland.landing.picture import draw_sites

    mh, mw = safety_map.shape
    camera = camera_from_args(args, mw, mh)
    if selection is None:
        selection = select_sites(safety_map, spec_from_args(args, camera))
    mavlink = None
    if args.mavlink:
        from safeland.landing.mavlink import send_landing_target
        if camera is None:
            raise SafelandError(MAVLINK_NEEDS_CAMERA)
        mavlink = {"endpoint": args.mavlink, "sent": False}
        if selection.best is not None:
            fields = send_landing_target(args.mavlink, selection.best, camera)
            mavlink = {"endpoint": args.mavlink, "sent": True,
                       "landing_target": {k: (round(v, 6) if isinstance(v, float) else v) for k, v in fields.items()}}
    zooms = parse_zooms(args.zooms) if getattr(args, "zooms", None) else None
    doc = sites_document(selection, (mh, mw), camera, source=str(stem), zooms=zooms, mavlink=mavlink,
                         disagreement_check=disagreement_record(args))
    out_dir = Path(out_dir)
    write_json(out_dir / f"{stem}_sites.json", doc)
    from safeland.static.mapping import COMPRESS_LEVEL  # the fast encode of every picture `map` writes

    write_picture(out_dir / f"{stem}_sites.{pictures}", draw_sites(image_rgb, safety_map, selection), pictures,
                  compress_level=COMPRESS_LEVEL)
