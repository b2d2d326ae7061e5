"""`safeland egomotion A B`: the homography mapping frame A's pixels into frame B."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "egomotion", help="estimate the camera motion (homography) between two frames",
        description="Estimate the homography H mapping pixels of frame A into frame B from the static "
                    "background (thesis Ch. 5), print it with its quality report, and optionally save JSON "
                    "and frame A warped into frame B. Exits 1 when the estimate is unreliable.")
    p.add_argument("frame_a", help="first image (any format Pillow reads)")
    p.add_argument("frame_b", help="second image, same size as the first")
    p.add_argument("--method", default=None, help="ncc, orb, sift or hybrid (default: the library default)")
    p.add_argument("--mask-a", help="image, non-zero on moving objects of frame A (excluded)")
    p.add_argument("--mask-b", help="image, non-zero on moving objects of frame B (excluded)")
    p.add_argument("--json", dest="json_out", help="write H and the quality report to this JSON file")
    p.add_argument("--warp", help="write frame A warped into frame B's pixel grid to this PNG")
    p.add_argument("--overwrite", action="store_true", help="replace existing --json / --warp files")
    p.set_defaults(func=handler)


def _mask(path, shape, flag):
    import numpy as np

    from safeland.errors import SafelandError
    from safeland.io import read_label_image

    m = read_label_image(path)
    m = m if m.ndim == 2 else m.max(axis=2)
    if m.shape != shape:
        raise SafelandError(f"{flag} {path}: mask is {m.shape[1]}x{m.shape[0]} but the frames are "
                            f"{shape[1]}x{shape[0]}; give a mask of the frame's size")
    return np.asarray(m) != 0


def handler(args: argparse.Namespace) -> int:
    import numpy as np

    from safeland.dynamic import egomotion as em
    from safeland.io import read_image, refuse_existing_files, write_json, write_png

    refuse_existing_files(args.json_out, args.warp, overwrite=args.overwrite)
    a = read_image(args.frame_a)
    b = read_image(args.frame_b)
    method = args.method or em.DEFAULT_METHOD
    ma = _mask(args.mask_a, a.shape[:2], "--mask-a") if args.mask_a else None
    mb = _mask(args.mask_b, b.shape[:2], "--mask-b") if args.mask_b else None
    H, info = em.estimate_homography(a, b, mask=ma, mask_b=mb, method=method)
    status = "reliable" if info.reliable else f"UNRELIABLE ({info.reason})"
    print(f"H (frame A -> frame B pixels), method {info.method}: {status}")
    for row in H:
        print("  " + "  ".join(f"{v: .6g}" for v in row))
    res = "n/a" if not np.isfinite(info.residual_px) else f"{info.residual_px:.3f} px"
    print(f"matches {info.n_matches}, inliers {info.n_inliers} ({info.inlier_ratio:.0%}), residual {res}, "
          f"{1000 * info.time_s:.1f} ms")
    if args.json_out:
        write_json(args.json_out, {"frame_a": str(args.frame_a), "frame_b": str(args.frame_b),
                                   "H": [[float(v) for v in row] for row in H], **info.to_dict()})
    if args.warp:
        write_png(args.warp, em.warp_map(a, H, b.shape[:2], nodata=0, interpolation="bilinear"))
    return 0 if info.reliable else 1
