"""`safeland labels`: convert a dataset's class masks to safety rank / score PNGs."""

from __future__ import annotations

import argparse

from safeland.cli.numbers import NON_NEGATIVE, POSITIVE, SEED


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "labels",
        help="convert a dataset's class masks to safety rank / score PNGs",
        description="Convert a dataset's class masks to safety ranks (uint8 PNG, 0 = very unsafe .. 4 = very "
                    "safe, or grades 0..2 with --levels 3; 255 = ignored) and/or continuous safety scores "
                    "(8-bit PNG, 0 = unsafe, 127 = moderate, 255 = safe). Writes OUT/ranks/<id>.png, "
                    "OUT/scores/<id>.png and OUT/labels.json (settings and rank histogram).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--dataset", required=True,
                   help="reader: aeroscapes, semantic_drone (icg), midair, uavid, valid, folder, or auto")
    p.add_argument("--root", required=True, help="dataset folder (shared or official layout)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--label-map", default=None,
                   help="built-in map name or JSON/YAML/TOML map file (default: the dataset's own map)")
    p.add_argument("--levels", type=int, choices=(5, 3), default=5, help="5 ordinal ranks or 3 continuous grades")
    p.add_argument("--margin-px", type=NON_NEGATIVE, default=0.0,
                   help="Ch. 4 margin: band of this many pixels around very unsafe regions set to unsafe")
    p.add_argument("--margin-m", type=NON_NEGATIVE, default=None, help="the same band in metres (needs --gsd-m)")
    p.add_argument("--gsd-m", type=POSITIVE, default=None, help="ground sampling distance, metres per pixel")
    p.add_argument("--scores", action="store_true", help="also write continuous score PNGs (0..255)")
    p.add_argument("--margin-sigma-px", type=NON_NEGATIVE, default=0.0,
                   help="Ch. 3 Gaussian margin for the score PNGs (standard deviation, pixels)")
    p.add_argument("--no-ranks", action="store_true", help="do not write rank PNGs (with --scores)")
    p.add_argument("--split", default="all", choices=("train", "val", "test", "all"), help="which split to convert")
    p.add_argument("--scheme", default="sequence",
                   help="split scheme: sequence, random, official or fold:F/N (see docs/datasets.md)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the random split scheme")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    from safeland.cli import add_no_progress_argument

    add_no_progress_argument(p)
    p.set_defaults(func=handler)


def handler(args) -> int:
    from pathlib import Path

    import numpy as np
    from tqdm import tqdm

    from safeland.training.datasets import create_reader
    from safeland.training.datasets.torch_dataset import _read_mask
    from safeland.errors import SafelandError
    from safeland.io import check_out_dir, ensure_out_dir, refuse_existing, write_json, write_png
    from safeland.labels import get_label_map, margin_px_from_m, scores_to_8bit, to_ranks, to_scores

    if args.no_ranks and not args.scores:
        raise SafelandError("--no-ranks leaves nothing to write; add --scores or drop --no-ranks")
    if args.margin_px < 0 or args.margin_sigma_px < 0:
        raise SafelandError("--margin-px and --margin-sigma-px must be >= 0 pixels")
    reader = create_reader(args.dataset, args.root)
    map_name = args.label_map or reader.default_label_map
    if map_name is None:
        raise SafelandError(f"the {reader.name} reader has no default label map; pass --label-map NAME_OR_FILE")
    label_map = get_label_map(map_name)
    margin_px = margin_px_from_m(args.margin_m, args.gsd_m, args.margin_px)
    samples = reader.samples(args.split, scheme=args.scheme, seed=args.seed)
    if not samples:
        raise SafelandError(f"--split {args.split}: no samples in that split of {args.root}")

    out = check_out_dir(args.out)  # created once the refusals below are past: a refused run leaves no folder
    jobs = []
    for s in samples:
        targets = {}
        if not args.no_ranks:
            targets["ranks"] = out / "ranks" / f"{s.id}.png"
        if args.scores:
            targets["scores"] = out / "scores" / f"{s.id}.png"
        jobs.append((s, targets))
    if not args.overwrite:  # check everything first: never leave a half-converted folder behind a refusal
        refuse_existing([p for _, t in jobs for p in t.values()], out)
    out = ensure_out_dir(out)

    hist = np.zeros(256, dtype=np.int64)
    for sample, targets in tqdm(jobs, desc=f"labels {reader.name}", unit="mask", disable=args.no_progress):
        mask = _read_mask(Path(sample.mask_path))
        if "ranks" in targets:
            ranks = to_ranks(mask, label_map, levels=args.levels, margin_px=margin_px, source=sample.mask_path)
            hist += np.bincount(ranks.ravel(), minlength=256)
            write_png(targets["ranks"], ranks)
        if "scores" in targets:
            scores = to_scores(mask, label_map, margin_sigma_px=args.margin_sigma_px, margin_px=margin_px,
                               source=sample.mask_path)
            write_png(targets["scores"], scores_to_8bit(scores))
    n_values = args.levels
    summary = {
        "dataset": reader.name, "root": str(reader.root), "layout": reader.layout, "split": args.split,
        "scheme": args.scheme, "label_map": label_map.name, "levels": args.levels, "margin_px": margin_px,
        "margin_sigma_px": args.margin_sigma_px, "frames": len(jobs),
        "ranks_written": not args.no_ranks, "scores_written": bool(args.scores),
        "histogram": ({str(v): int(hist[v]) for v in range(n_values)} | {"ignored": int(hist[255])})
        if not args.no_ranks else None,
    }
    write_json(out / "labels.json", summary)
    print(f"wrote {len(jobs)} frame(s) to {out}")
    return 0
