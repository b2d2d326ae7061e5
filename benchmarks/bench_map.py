"""`safeland map` throughput: photos per second, per-stage milliseconds and the network's share of the time.

    python benchmarks/bench_map.py [--photos 8] [--sizes 1500x1000,4000x3000] [--backends onnx,torch]
                                   [--data ../shared/data] [--threads N]

Photos are real Semantic Drone images (1500x1000; the 4000x3000 ones are the same photos upscaled with
cv2.INTER_CUBIC, saved as JPEG quality 90 like a camera's), mapped with the shipped model through
`safeland.mapping.map_photos`, the code behind `safeland map`, with the default outputs (ranks, overlay, npz)
and with `--sites` (1.5 m disc at 0.02 m/px, `--zooms 1,2`, `--zoom-tiles needed`). Prints:

1. start-up: a fresh interpreter until the model is ready (CLI parser built + `Predictor.load`), cache warm,
   and once with an empty cache (the ONNX export);
2. per configuration: photos/s (wall), and per photo: read (JPEG decode, in the reader thread), predict (of
   which network = time inside onnxruntime/PyTorch), write (encodes + files, + site search with --sites, in
   the writer threads), all in ms; network share = network time / wall time;
3. with --sites, one photo's landing stages run one after the other: 1x pass, 2x pass (needed tiles / all
   tiles), merge, site search, sites document and picture.
Stage times of threads overlap, so read + predict + write exceeds the wall time per photo on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make_photos(src: Path, n: int, size: tuple[int, int], folder: Path) -> list[tuple[str, str]]:
    files = sorted((src / "images").glob("*.jpg"))[:n]
    if len(files) < n:
        raise SystemExit(f"need {n} photos in {src}/images, found {len(files)}")
    jobs = []
    for f in files:
        img = cv2.imread(str(f))
        if (img.shape[1], img.shape[0]) != size:
            img = cv2.resize(img, size, interpolation=cv2.INTER_CUBIC)
        out = folder / f"{f.stem}_{size[0]}x{size[1]}.jpg"
        cv2.imwrite(str(out), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        jobs.append((str(out), out.stem))
    return jobs


def startup_s(backend: str, cache: str | None, repeat: int = 3) -> float:
    """Median wall time of a fresh interpreter that builds the CLI parser and loads the model."""
    code = ("from safeland.cli import build_parser; build_parser(); from safeland.inference import Predictor; "
            f"Predictor.load('default', backend={backend!r})")
    env = dict(os.environ)
    if cache:
        env["SAFELAND_CACHE_DIR"] = cache
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=env, check=True, cwd=ROOT)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def run_config(jobs, backend: str, sites: bool, threads: int | None, out: Path) -> dict:
    from safeland.cli.sites import cautious_predictor
    from safeland.inference import Predictor
    from safeland.landing import LandingSpec, select_sites, sites_document
    from safeland.mapping import StageTimes, map_photos
    from safeland.viz import draw_sites

    pred = Predictor.load("default", backend=backend, threads=threads)
    spec = LandingSpec(gsd_m=0.02, top_k=3)
    predict = cautious_predictor(pred, (1.0, 2.0), spec) if sites else None

    def after(rgb, site_map, stem):
        from safeland.io import write_json, write_png

        sel = select_sites(site_map, spec)
        write_json(out / f"{stem}_sites.json", sites_document(sel, site_map.shape, None, source=stem, zooms=(1, 2)))
        write_png(out / f"{stem}_sites.png", draw_sites(rgb, site_map, sel), compress_level=1)

    map_photos(pred, jobs[:1], out, predict=predict, after=after if sites else None)  # warm-up
    pred.network_s = 0.0
    times = StageTimes()
    map_photos(pred, jobs, out, predict=predict, after=after if sites else None, times=times)
    n = times.n
    return {"photos_s": times.per_second, "read": 1e3 * times.read_s / n, "predict": 1e3 * times.compute_s / n,
            "network": 1e3 * pred.network_s / n, "write": 1e3 * times.write_s / n,
            "wall": 1e3 * times.wall_s / n, "share": pred.network_s / times.wall_s}


def landing_stages(path: str, backend: str, threads: int | None, repeat: int = 3) -> dict:
    from safeland.inference import Predictor, merge_cautious
    from safeland.io import read_image
    from safeland.landing import LandingSpec, landable_mask, select_sites, sites_document
    from safeland.viz import draw_sites

    pred = Predictor.load("default", backend=backend, threads=threads)
    spec = LandingSpec(gsd_m=0.02, top_k=3)
    rgb = read_image(path)
    stages: dict[str, list[float]] = {}

    def timed(name, fn):
        t = time.perf_counter()
        r = fn()
        stages.setdefault(name, []).append(1e3 * (time.perf_counter() - t))
        return r

    for _ in range(repeat + 1):
        one = timed("1x pass", lambda: pred.predict(rgb))
        mask = landable_mask(one, spec)
        timed("2x pass, all tiles", lambda: pred._predict_at(rgb, None, 2.0))
        needed = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        two = timed("2x pass, needed tiles", lambda: pred._predict_at(rgb, None, 2.0, needed=needed, fill=one))
        merged = timed("merge", lambda: merge_cautious([one, two]))
        sel = timed("site search (select_sites)", lambda: select_sites(merged, spec))
        timed("sites document", lambda: sites_document(sel, merged.shape, None, zooms=(1, 2)))
        timed("sites picture", lambda: draw_sites(rgb, merged, sel))
    stages = {k: float(np.median(v[1:])) for k, v in stages.items()}  # the first round warms up
    stages["landable share of the 1x map"] = float(mask.mean())
    return stages


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--photos", type=int, default=8)
    ap.add_argument("--sizes", default="1500x1000,4000x3000")
    ap.add_argument("--backends", default="onnx,torch")
    ap.add_argument("--threads", type=int, default=None, help="inference threads (default: the backend's)")
    ap.add_argument("--no-startup", action="store_true")
    args = ap.parse_args()
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}, {os.cpu_count()} CPUs")
    backends = args.backends.split(",")
    if not args.no_startup:
        print("\n| start-up (fresh interpreter to model ready) | s |\n|---|---|")
        with tempfile.TemporaryDirectory() as cold:
            for b in backends:
                if b == "onnx":
                    print(f"| onnx, empty cache (exports once) | {startup_s(b, cold, repeat=1):.2f} |")
                print(f"| {b}{', cache warm' if b == 'onnx' else ''} | {startup_s(b, cold if b == 'onnx' else None):.2f} |")
    src = Path(args.data) / "semantic_drone"
    print("\n| photo | backend | --sites | photos/s | wall ms/photo | read ms | predict ms | network ms | "
          "write ms | network share |\n|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for size_text in args.sizes.split(","):
            size = tuple(int(v) for v in size_text.split("x"))
            jobs = make_photos(src, args.photos, size, tmp)
            for b in backends:
                for sites in (False, True):
                    out = tmp / f"out_{size_text}_{b}_{sites}"
                    r = run_config(jobs, b, sites, args.threads, out)
                    print(f"| {size_text} | {b} | {'yes' if sites else 'no'} | {r['photos_s']:.2f} | {r['wall']:.0f} | "
                          f"{r['read']:.0f} | {r['predict']:.0f} | {r['network']:.0f} | {r['write']:.0f} | "
                          f"{r['share']:.0%} |", flush=True)
        print("\n| landing stages, one 1500x1000 photo, one after the other | " +
              " | ".join(backends) + " |\n|---|" + "---|" * len(backends))
        path = make_photos(src, 1, (1500, 1000), tmp)[0][0]
        rows = [landing_stages(path, b, args.threads) for b in backends]
        for k in rows[0]:
            cells = " | ".join(f"{r[k]:.0%}" if k.startswith("landable") else f"{r[k]:.0f} ms" for r in rows)
            print(f"| {k} | {cells} |")


if __name__ == "__main__":
    main()
