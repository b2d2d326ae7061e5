"""`safeland sim`: render procedural aerial frames or a moving-camera sequence with exact ground truth."""

from __future__ import annotations

import argparse

from safeland.cli.numbers import COUNT, FINITE, FOV_DEG, NON_NEGATIVE_INT, PITCH_DEG, POSITIVE, SEED, number


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sim", help="render simulated aerial frames with exact labels, ranks, depth and normals",
        description="Render a seeded procedural world. One frame: frame_0000_*. Several frames: a moving camera "
                    "with walking people and driving cars, plus sequence.json (trajectories, boxes, homographies).")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=SEED, default=0, help="world seed (default 0)")
    p.add_argument("--frames", type=COUNT, default=1, help="number of frames (default 1 = one static frame)")
    p.add_argument("--size", type=number(8, integer=True), nargs="+", default=[512], metavar="PX",
                   help="image size: N (square) or W H (default 512)")
    p.add_argument("--altitude-m", type=POSITIVE, default=30.0, help="camera height above ground (default 30)")
    p.add_argument("--pitch-deg", type=PITCH_DEG, default=0.0, help="optical axis from nadir, [0, 90) (default 0)")
    p.add_argument("--fov-deg", type=FOV_DEG, default=60.0, help="horizontal field of view (default 60)")
    p.add_argument("--fps", type=POSITIVE, default=10.0, help="sequence frame rate (default 10)")
    p.add_argument("--velocity-mps", type=FINITE, nargs=2, default=[1.0, 2.0], metavar=("VE", "VN"),
                   help="camera ground velocity east, north (default 1 2)")
    p.add_argument("--yaw-rate-dps", type=FINITE, default=3.0, help="camera yaw rate, deg/s (default 3)")
    p.add_argument("--climb-mps", type=FINITE, default=-0.5, help="vertical speed, negative = down (default -0.5)")
    p.add_argument("--people", type=NON_NEGATIVE_INT, default=8, help="moving people in a sequence (default 8)")
    p.add_argument("--cars", type=NON_NEGATIVE_INT, default=4, help="moving cars in a sequence (default 4)")
    p.add_argument("--format", choices=["npz", "png"], default="npz",
                   help="depth/normals as frame_*_geometry.npz (float32, default) or as PNGs: depth in "
                        "centimetres (uint16, 0 = sky) and normals as RGB ((n + 1) / 2 * 255)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier simulation in --out")
    from safeland.cli import add_no_progress_argument

    add_no_progress_argument(p)
    p.set_defaults(func=handler)


def _write_frame(out, i: int, frame, fmt: str) -> None:
    import numpy as np

    from safeland import io

    stem = f"frame_{i:04d}"
    io.write_png(out / f"{stem}_rgb.png", frame.rgb)
    io.write_png(out / f"{stem}_ids.png", frame.class_ids)
    io.write_png(out / f"{stem}_ranks.png", frame.ranks)
    if fmt == "npz":
        io.write_npz(out / f"{stem}_geometry.npz", depth_m=frame.depth_m, normals=frame.normals,
                     instance_ids=frame.instance_ids)
        return
    finite = np.isfinite(frame.depth_m)
    depth_cm = np.where(finite, np.clip(np.round(frame.depth_m * 100.0), 1, 65535), 0).astype(np.uint16)
    io.write_png(out / f"{stem}_depth_cm.png", depth_cm)
    n = np.nan_to_num(frame.normals, nan=0.0)
    io.write_png(out / f"{stem}_normals.png", np.round((n + 1.0) * 127.5).clip(0, 255).astype(np.uint8))


def handler(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from safeland import io
    from safeland.errors import SafelandError
    from safeland.sim import render_scene, simulate_sequence

    if len(args.size) not in (1, 2):
        raise SafelandError(f"--size takes N or W H, got {len(args.size)} numbers")
    size = (args.size[0], args.size[0]) if len(args.size) == 1 else tuple(args.size)
    if args.frames < 1:
        raise SafelandError(f"--frames must be at least 1, got {args.frames}")
    out = io.check_out_dir(args.out)
    if not args.overwrite:  # frame files or the scene/sequence description of an earlier run
        earlier = sorted(out.glob("frame_*")) + [out / n for n in ("scene.json", "sequence.json") if (out / n).exists()]
        io.refuse_existing(earlier, out)
    meta = {"label_map": "sim", "seed": args.seed, "format": args.format}
    if args.frames == 1:
        frame = render_scene(seed=args.seed, size_px=size, altitude_m=args.altitude_m, pitch_deg=args.pitch_deg,
                             hfov_deg=args.fov_deg)
        out = io.ensure_out_dir(out)
        _write_frame(out, 0, frame, args.format)
        cam = frame.camera
        meta.update({
            "camera": {"width_px": cam.width_px, "height_px": cam.height_px, "fx_px": cam.fx_px, "fy_px": cam.fy_px,
                       "cx_px": cam.cx_px, "cy_px": cam.cy_px, "pitch_deg": cam.pitch_deg,
                       "altitude_m": cam.altitude_m},
            "position_m": frame.position_m.tolist(), "yaw_deg": frame.yaw_deg,
            "ground_to_image": frame.ground_to_image().tolist(),
        })
        io.write_json(out / "scene.json", meta)
        print(f"wrote 1 frame to {out}")
        return 0
    scenario = simulate_sequence(seed=args.seed, n_frames=args.frames, fps=args.fps, size_px=size,
                                 altitude_m=args.altitude_m, pitch_deg=args.pitch_deg, hfov_deg=args.fov_deg,
                                 velocity_mps=args.velocity_mps, yaw_rate_dps=args.yaw_rate_dps,
                                 climb_mps=args.climb_mps, n_people=args.people, n_cars=args.cars,
                                 progress=not args.no_progress)
    out = io.ensure_out_dir(out)
    for i, frame in enumerate(tqdm(scenario.frames, desc="writing", unit="frame", disable=args.no_progress)):
        _write_frame(out, i, frame, args.format)
    meta.update(scenario.to_dict())
    io.write_json(out / "sequence.json", meta)
    print(f"wrote {len(scenario.frames)} frames and sequence.json to {out}")
    return 0
