"""`safeland map` throughput: photos per second, per-stage milliseconds and the network's share of the time.

    python benchmarks/bench_map.py [--photos 8] [--sizes 1500x1000,4000x3000] [--backends onnx,torch]
                                   [--data ../shared/data] [--threads N]
    python benchmarks/bench_map.py --zoom-tiles-check [--backends onnx]

Photos are real Semantic Drone images (1500x1000; the 4000x3000 ones are the same photos upscaled with
cv2.INTER_CUBIC, saved as JPEG quality 90 like a camera's), mapped with the shipped model through
`safeland.static.mapping.map_photos`, the code behind `safeland map`, with the default outputs (ranks, overlay, npz)
and with `--sites` (1.5 m disc at 0.02 m/px, `--zooms 1,2`, `--zoom-tiles sites` unless --zoom-tiles says
otherwise), the pictures as JPEG unless `--pictures png`. Prints:

1. start-up: a fresh interpreter until the model is ready (CLI parser built + `Predictor.load`), cache warm,
   and once with an empty cache (the ONNX export);
2. per configuration: photos/s (wall), and per photo: read (JPEG decode, in the reader thread), predict (of
   which network = time inside onnxruntime/PyTorch), write (encodes + files, + site search with --sites, in
   the writer threads), all in ms; network share = network time / wall time;
3. with --sites, one photo's landing stages run one after the other: 1x pass, 2x pass (all tiles / needed
   tiles / the sites' tiles with the site search rounds), merge, site search, sites document and picture.
The header also gives this host's speed for the network alone: the shipped model on one 512x512 tile, median
of 10 runs with one and two threads (figures of other machines scale roughly with it; the issue's goals were set
on a host where this was about 37 ms with two threads).
Stage times of threads overlap, so read + predict + write exceeds the wall time per photo on 2 cores.
With --zoom-tiles-check it only compares `--zoom-tiles sites` and `needed` with `all` on the landing
benchmark's val and test images (top-3 sites and refusals; network calls; time).
"""

from __future__ import annotations

import argparse
import json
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
    code = ("from safeland.cli import build_parser; build_parser(); from safeland.static.predictor import Predictor; "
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


def run_child(*argv: str) -> dict:
    """This script run in a fresh process with `argv`; the JSON of its last line (its figures)."""
    proc = subprocess.run([sys.executable, __file__, *argv], check=True, capture_output=True, text=True)
    return json.loads(proc.stdout.splitlines()[-1])


def tile_ms(backend: str, threads: int, repeat: int = 10) -> float:
    """Median wall ms of the shipped model on one 512x512 tile (the host's network speed)."""
    from safeland.static.predictor import Predictor

    predictor = Predictor.load("default", backend=backend, threads=threads)
    x = np.random.default_rng(0).random((3, 512, 512), dtype=np.float32)
    for _ in range(2):
        predictor._run_one(x, None)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        predictor._run_one(x, None)
        times.append(time.perf_counter() - t)
    return 1000 * float(np.median(times))


def run_config(jobs, backend: str, sites: bool, threads: int | None, out: Path, zoom_tiles: str = "sites",
               pictures: str = "jpg") -> dict:
    from safeland.static.predictor import Predictor
    from safeland.landing import LandingSpec, landing_map_predictor, select_sites, sites_document
    from safeland.static.mapping import StageTimes, map_photos
    from safeland.landing.picture import draw_sites

    pred = Predictor.load("default", backend=backend, threads=threads)
    spec = LandingSpec(gsd_m=0.02, top_k=3)
    both = landing_map_predictor(pred, (1.0, 2.0), spec, zoom_tiles) if sites else None

    def predict(rgb, dfi):  # as `safeland map --sites` (safeland.cli.sites.site_map_predictor)
        first, site_map, selection = both(rgb, dfi)
        return first, (site_map, selection)

    def after(rgb, chosen, stem):
        from safeland.io import write_json, write_picture

        site_map, sel = chosen
        sel = sel if sel is not None else select_sites(site_map, spec)
        write_json(out / f"{stem}_sites.json", sites_document(sel, site_map.shape, None, source=stem, zooms=(1, 2)))
        write_picture(out / f"{stem}_sites.{pictures}", draw_sites(rgb, site_map, sel), pictures, compress_level=1)

    kw = {"pictures": pictures, **({"predict": predict, "after": after} if sites else {})}
    map_photos(pred, jobs[:1], out, **kw)  # warm-up
    pred.network_s, pred.network_calls = 0.0, 0
    times = StageTimes()
    map_photos(pred, jobs, out, times=times, **kw)
    n = times.n
    return {"photos_s": times.per_second, "read": 1e3 * times.read_s / n, "predict": 1e3 * times.compute_s / n,
            "network": 1e3 * pred.network_s / n, "write": 1e3 * times.write_s / n,
            "wall": 1e3 * times.wall_s / n, "share": pred.network_s / times.wall_s, "calls": pred.network_calls / n}


def landing_stages(path: str, backend: str, threads: int | None, repeat: int = 3) -> dict:
    from safeland.static.predictor import Predictor
    from safeland.static.merge import merge_cautious
    from safeland.io import read_image
    from safeland.landing import LandingSpec, landable_mask, select_sites, select_sites_cautious, sites_document
    from safeland.landing.picture import draw_sites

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
        two = timed("2x pass, all tiles", lambda: pred._predict_at(rgb, None, 2.0))
        passes = pred.cautious_passes(rgb)  # runs the 1x pass again (not timed)

        def needed_tiles():
            passes.require(cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0)
            return passes.merged()
        timed("2x pass + merge, needed tiles", needed_tiles)
        merged = timed("merge (all tiles)", lambda: merge_cautious([one, two]))
        sel = timed("site search (select_sites)", lambda: select_sites(merged, spec))
        res = timed("2x pass + merge + site search, zoom-tiles sites",
                    lambda: select_sites_cautious(pred.cautious_passes(rgb), spec))  # incl. a 1x pass
        timed("sites document", lambda: sites_document(sel, merged.shape, None, zooms=(1, 2)))
        timed("sites picture", lambda: draw_sites(rgb, merged, sel))
    stages = {k: float(np.median(v[1:])) for k, v in stages.items()}  # the first round warms up
    stages["2x pass + merge + site search, zoom-tiles sites"] -= stages["1x pass"]
    stages["landable share of the 1x map"] = float(mask.mean())
    stages["2x tiles run, zoom-tiles sites (of all)"] = f"{res.tiles_run} of {res.tiles_total}, {res.rounds} rounds"
    return stages


def zoom_tiles_check(data: Path, backend: str, threads: int | None, limit: int | None = None) -> None:
    """`--zoom-tiles sites` and `needed` against `all` on the landing benchmark's val and test images: the
    top-3 sites (every field of `LandingSite.to_dict`) and refusals must be identical; prints the network
    calls (1x + 2x tiles) and the time of each."""
    from safeland.training.datasets import create_reader
    from safeland.static.predictor import Predictor
    from safeland.io import read_image
    from safeland.landing import LandingSpec, landing_map_predictor, select_sites

    pred = Predictor.load("default", backend=backend, threads=threads)
    spec = LandingSpec(gsd_m=0.02, top_k=3)  # evaluate-landing's default footprint, 3 sites
    modes = ("all", "needed", "sites")
    print("\n| dataset | split | images | identical to all: needed, sites | network calls all / needed / sites | "
          "s/image (cautious map + site search) all / needed / sites |\n|---|---|---|---|---|---|")
    for name in ("semantic_drone", "aeroscapes"):
        reader = create_reader(name, data / name)
        for split in ("val", "test"):
            n = 0
            same = dict.fromkeys(modes, 0)
            calls = dict.fromkeys(modes, 0)
            secs = dict.fromkeys(modes, 0.0)
            for sample in reader.samples(split)[:limit]:
                rgb = read_image(sample.image_path)
                got = {}
                for mode in modes:
                    c0, t = pred.network_calls, time.perf_counter()
                    _, m, sel = landing_map_predictor(pred, (1.0, 2.0), spec, mode)(rgb)
                    sel = sel if sel is not None else select_sites(m, spec)
                    secs[mode] += time.perf_counter() - t
                    calls[mode] += pred.network_calls - c0
                    got[mode] = ([st.to_dict() for st in sel.sites], sel.refusal)
                n += 1
                for mode in modes:
                    same[mode] += got[mode] == got["all"]
                if got["sites"] != got["all"]:
                    print(f"DIFFERENT: {name} {split} {sample.image_path}", flush=True)
            print(f"| {name} | {split} | {n} | {same['needed']}/{n}, {same['sites']}/{n} | "
                  f"{calls['all']} / {calls['needed']} / {calls['sites']} | "
                  + " / ".join(f"{secs[m] / n:.3f}" for m in modes) + " |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--photos", type=int, default=8)
    ap.add_argument("--sizes", default="1500x1000,4000x3000")
    ap.add_argument("--backends", default="onnx,torch")
    ap.add_argument("--threads", type=int, default=None, help="inference threads (default: the backend's)")
    ap.add_argument("--no-startup", action="store_true")
    ap.add_argument("--zoom-tiles-check", action="store_true",
                    help="only compare --zoom-tiles sites and needed with all on the landing benchmark's val/test "
                         "images")
    ap.add_argument("--zoom-tiles", default="sites", choices=("sites", "needed", "all"),
                    help="--zoom-tiles of the --sites rows (default sites, as safeland map)")
    ap.add_argument("--configs", default="no,yes", help="which --sites rows: no, yes or no,yes")
    ap.add_argument("--pictures", default="jpg", choices=("jpg", "png"),
                    help="format of the pictures (overlay, sites picture), as safeland map --pictures")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--stages", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--limit", type=int, default=None, help="with --zoom-tiles-check: first N images per split")
    ap.add_argument("--tile", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.tile:  # a child process: the host's network speed
        b, threads = args.tile.split(",")
        print(json.dumps(tile_ms(b, int(threads))))
        return
    if not args.one:
        print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}, {os.cpu_count()} CPUs")
    backends = args.backends.split(",")
    if not args.one and not args.stages:
        for b in backends:
            ms = [run_child("--tile", f"{b},{n}") for n in (1, 2)]
            print(f"# host: the shipped model on one 512x512 tile with {b}: {ms[0]:.0f} ms (1 thread), "
                  f"{ms[1]:.0f} ms (2 threads)")
    if args.zoom_tiles_check:
        zoom_tiles_check(Path(args.data), backends[0], args.threads, args.limit)
        return
    if not args.no_startup and not args.one:
        print("\n| start-up (fresh interpreter to model ready) | s |\n|---|---|")
        with tempfile.TemporaryDirectory() as cold:
            for b in backends:
                if b == "onnx":
                    print(f"| onnx, empty cache (exports once) | {startup_s(b, cold, repeat=1):.2f} |")
                print(f"| {b}{', cache warm' if b == 'onnx' else ''} | {startup_s(b, cold if b == 'onnx' else None):.2f} |")
    src = Path(args.data) / "semantic_drone"
    if args.stages:  # a child process: the landing stages of one photo with one backend
        b, path = args.stages.split(",", 1)
        print(json.dumps(landing_stages(path, b, args.threads)))
        return
    if args.one:  # a child process: one configuration, its figures as JSON on the last line
        size_text, b, sites, folder = args.one.split(",", 3)
        jobs = [(str(f), f.stem) for f in sorted(Path(folder).glob(f"*_{size_text}.jpg"))]
        out = Path(folder) / f"out_{size_text}_{b}_{sites}"
        print(json.dumps(run_config(jobs, b, sites == "1", args.threads, out, args.zoom_tiles, args.pictures)))
        return
    threads = ["--threads", str(args.threads)] if args.threads else []
    print("\n| photo | backend | --sites | photos/s | wall ms/photo | read ms | predict ms | network ms | "
          "write ms | network share | network calls/photo |\n|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for size_text in args.sizes.split(","):
            size = tuple(int(v) for v in size_text.split("x"))
            make_photos(src, args.photos, size, tmp)
            for b in backends:
                for sites in [c == "yes" for c in args.configs.split(",")]:
                    # each configuration in a fresh process: no thread pools of an earlier backend left spinning
                    r = run_child("--one", f"{size_text},{b},{int(sites)},{tmp}", "--data", args.data, *threads,
                                  "--zoom-tiles", args.zoom_tiles, "--pictures", args.pictures)
                    print(f"| {size_text} | {b} | {'yes' if sites else 'no'} | {r['photos_s']:.2f} | {r['wall']:.0f} | "
                          f"{r['read']:.0f} | {r['predict']:.0f} | {r['network']:.0f} | {r['write']:.0f} | "
                          f"{r['share']:.0%} | {r['calls']:.1f} |", flush=True)
        if "yes" not in args.configs.split(","):
            return
        print("\n| landing stages, one 1500x1000 photo, one after the other | " +
              " | ".join(backends) + " |\n|---|" + "---|" * len(backends))
        path = make_photos(src, 1, (1500, 1000), tmp)[0][0]
        rows = [run_child("--stages", f"{b},{path}", "--data", args.data, *threads) for b in backends]
        for k in rows[0]:
            cells = " | ".join(f"{r[k]:.0%}" if k.startswith("landable") else r[k] if isinstance(r[k], str)
                               else f"{r[k]:.0f} ms" for r in rows)
            print(f"| {k} | {cells} |")


if __name__ == "__main__":
    main()
