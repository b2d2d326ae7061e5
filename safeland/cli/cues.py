"""`safeland cues`: depth maps (or RGB images + a depth model) -> flatness, inclination and DFI images."""

from __future__ import annotations

import argparse

from safeland.cli.numbers import COUNT, FOV_DEG, POSITIVE, number


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "cues", help="geometric cues (depth, flatness, inclination = DFI) from depth maps",
        description="Write <stem>_depth.png (normalised inverse depth, bright = near), <stem>_flatness.png, "
                    "<stem>_inclination.png (0 = horizontal, 255 = vertical) and <stem>_dfi.png (the three as RGB) "
                    "for each depth map. With --depth-model the inputs are RGB images and depth is estimated.")
    p.add_argument("inputs", nargs="+", metavar="DEPTH", help="depth files (or RGB images with --depth-model)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--format", choices=["midair", "npy", "png16", "exr"], default=None,
                   help="depth file format (default: from the suffix; .png is png16)")
    p.add_argument("--scale", type=POSITIVE, default=1.0, help="multiplier from stored values to metres (default 1)")
    p.add_argument("--fov-deg", type=FOV_DEG, default=None,
                   help="horizontal field of view (default 90 for midair, else 60)")
    p.add_argument("--pitch-deg", type=number(0, 180), default=None,
                   help="camera pitch from nadir, sets the zenith for inclination (default 90 = level for "
                        "midair, else 0 = nadir)")
    p.add_argument("--ksize", type=COUNT, default=13, help="flatness Gaussian / normal averaging size in px (odd)")
    p.add_argument("--npz", action="store_true", help="also write <stem>_dfi.npz with float32 dfi and depth")
    p.add_argument("--depth-model", default=None,
                   help="transformers depth model folder or hub id (extra 'depth'); inputs are then RGB images")
    p.add_argument("--metric", action="store_true", help="the --depth-model predicts metres (else relative)")
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    from safeland.cli import add_no_progress_argument

    add_no_progress_argument(p)
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np
    from tqdm import tqdm

    from safeland import io
    from safeland.static import cues
    from safeland.errors import SafelandError

    out = io.check_out_dir(args.out)
    midair = args.format == "midair"
    fov = args.fov_deg if args.fov_deg is not None else (cues.MIDAIR_HFOV_DEG if midair else cues.DEFAULT_HFOV_DEG)
    pitch = args.pitch_deg if args.pitch_deg is not None else (90.0 if midair else 0.0)
    up = cues.up_from_pitch(pitch)
    if args.ksize < 1 or args.ksize % 2 == 0:
        raise SafelandError(f"--ksize must be an odd number of pixels, got {args.ksize}")
    provider = cues.TransformersDepth(args.depth_model, metric=args.metric) if args.depth_model else None
    stems = [Path(p).stem for p in args.inputs]
    if len(set(stems)) != len(stems):
        raise SafelandError("two inputs share a file name stem, so their outputs would overwrite each other; "
                            "run them into different --out folders")
    # every input is read once before anything is written, so a bad file leaves no partial output folder
    if provider is not None:
        io.check_images(args.inputs)
    else:
        for path in args.inputs:
            _read_valid_depth(path, args)
    suffixes = ("_depth.png", "_flatness.png", "_inclination.png", "_dfi.png") + (("_dfi.npz",) if args.npz else ())
    if not args.overwrite:
        io.refuse_existing([out / f"{stem}{suf}" for stem in stems for suf in suffixes], out)
    out = io.ensure_out_dir(out)
    for path in tqdm(args.inputs, desc="cues", unit="map", disable=args.no_progress or len(args.inputs) < 3):
        if provider is not None:
            depth = provider.estimate(io.read_image(path), source=path)
            _require_valid_depth(depth, path)
        else:
            depth = _read_valid_depth(path, args)
        stack = cues.dfi(depth, hfov_deg=fov, ksize=args.ksize, up=up)
        u8 = np.round(np.clip(stack, 0, 1) * 255).astype(np.uint8)
        stem = Path(path).stem
        io.write_png(out / f"{stem}_depth.png", u8[..., 0])
        io.write_png(out / f"{stem}_flatness.png", u8[..., 1])
        io.write_png(out / f"{stem}_inclination.png", u8[..., 2])
        io.write_png(out / f"{stem}_dfi.png", u8)
        if args.npz:
            io.write_npz(out / f"{stem}_dfi.npz", dfi=stack, depth=depth.astype(np.float32))
    print(f"wrote cues for {len(args.inputs)} map(s) to {out}")
    return 0


def _require_valid_depth(depth, path) -> None:
    from safeland.static import cues
    from safeland.errors import SafelandError

    if not cues.valid_depth_mask(depth).any():
        raise SafelandError(f"{path}: has no valid depth (all NaN, infinite or <= 0); check --format/--scale")


def _read_valid_depth(path, args: argparse.Namespace):
    from safeland.static import cues

    depth = cues.read_depth(path, args.format, args.scale)
    _require_valid_depth(depth, path)
    return depth
