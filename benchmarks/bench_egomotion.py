"""Ego-motion benchmark: accuracy and speed of `safeland.dynamic.egomotion` on real aerial frames.

(a) corner error (px) on real AeroScapes (1280x720) and Semantic Drone (1500x1000) frames warped by known
    random homographies (`random_homography`: shift <= 10 % of the frame, rotation <= 10 deg, scale 0.9-1.1,
    perspective <= 5 % edge scale change), plus gain and sensor noise, with pasted moving objects (crops of
    other frames moved 20-60 px against the background between the two frames), masked or not;
(b) photometric alignment on real consecutive AeroScapes frames: mean |gray difference| over the valid
    overlap after warping frame t into frame t+1, ground-truth person/bike/car pixels (ids 1, 2, 3) excluded,
    versus no warp (identity); the estimators get those pixels as masks;
(c) time per 1280x720 pair (single estimates without prior from (a), and `EgoMotion.update` with the
    previous H as prior over the (b) sequences).

Run:  python benchmarks/bench_egomotion.py [--n 40] [--methods ncc,hybrid,orb,sift] [--threads 2]
Reads ../shared/data (or $SAFELAND_DATA); research data, never copied into the project.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.dynamic import egomotion as em  # noqa: E402
from safeland.io import read_image, read_label_image  # noqa: E402

MOVER_IDS = (1, 2, 3)  # AeroScapes person, bike, car


def data_root() -> Path:
    return Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data"))


def make_pair(img: np.ndarray, donor: np.ndarray, rng: np.random.Generator, n_movers: int = 8):
    """Frame A (with movers), frame B = warp(A background) + moved movers, H_true, masks A and B."""
    h, w = img.shape[:2]
    H = em.random_homography(img.shape, rng)
    b = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR)
    a = img.copy()
    boxes_a, boxes_b = [], []
    for _ in range(n_movers):
        side = int(rng.uniform(0.06, 0.14) * w)
        sh = min(side, donor.shape[0] - 1, h - 1)
        sw = min(side, donor.shape[1] - 1, w - 1)
        dy, dx = rng.integers(0, donor.shape[0] - sh), rng.integers(0, donor.shape[1] - sw)
        obj = donor[dy:dy + sh, dx:dx + sw]
        x, y = int(rng.integers(0, w - sw)), int(rng.integers(0, h - sh))
        a[y:y + sh, x:x + sw] = obj
        boxes_a.append((x, y, x + sw - 1, y + sh - 1))
        # The object moves 20-60 px against the ground while the camera moves by H.
        cx, cy = em.map_points(H, np.array([[x + sw / 2, y + sh / 2]]))[0]
        ang, dist = rng.uniform(0, 2 * np.pi), rng.uniform(20, 60)
        bx = int(np.clip(cx + dist * np.cos(ang) - sw / 2, 0, w - sw))
        by = int(np.clip(cy + dist * np.sin(ang) - sh / 2, 0, h - sh))
        b[by:by + sh, bx:bx + sw] = obj
        boxes_b.append((bx, by, bx + sw - 1, by + sh - 1))
    gain = rng.uniform(0.95, 1.05)
    b = np.clip(b.astype(np.float32) * gain + rng.normal(0, 2.0, b.shape), 0, 255).astype(np.uint8)
    bg_b = cv2.warpPerspective(img, H, (w, h), flags=cv2.INTER_LINEAR)
    bg_b = np.clip(bg_b.astype(np.float32) * gain + rng.normal(0, 2.0, b.shape), 0, 255).astype(np.uint8)
    mask_a = em.boxes_to_mask(np.array(boxes_a), (h, w), pad_px=4)
    mask_b = em.boxes_to_mask(np.array(boxes_b), (h, w), pad_px=4)
    return img, bg_b, a, b, H, mask_a, mask_b


def bench_corners(name: str, files: list[Path], methods: list[str], n: int, seed: int, timing: dict):
    rng = np.random.default_rng(seed)
    idx = np.linspace(0, len(files) - 1, min(n, len(files))).round().astype(int)
    rows = {}
    for k, i in enumerate(idx):
        img = read_image(files[i])
        donor = read_image(files[idx[(k + len(idx) // 2) % len(idx)]])
        clean_a, clean_b, a, b, Ht, ma, mb = make_pair(img, donor, rng)
        cases = {"no movers": (clean_a, clean_b, None, None), "movers unmasked": (a, b, None, None),
                 "movers masked": (a, b, ma, mb)}
        for cond, (fa, fb, m1, m2) in cases.items():
            for method in methods:
                c0 = time.process_time()
                H, info = em.estimate_homography(fa, fb, mask=m1, mask_b=m2, method=method)
                cpu = time.process_time() - c0
                r = rows.setdefault((cond, method), {"err": [], "t": [], "unrel": 0, "rel_err": []})
                r["err"].append(em.corner_error_px(H, Ht, img.shape))
                if info.reliable:
                    r["rel_err"].append(r["err"][-1])
                r["t"].append(info.time_s)
                r["unrel"] += not info.reliable
                if img.shape[:2] == (720, 1280):
                    timing.setdefault(method, []).append((info.time_s, cpu))
    print(f"\n(a) corner error on {name}: {len(idx)} frames, {idx.size and read_image(files[0]).shape[1]} px wide, "
          "mean of the 4 frame-corner distances per pair")
    print("(an unreliable estimate is scored as returned: the identity; 'max reliable' = worst error among the "
          "estimates flagged reliable)")
    print(f"{'condition':<17} {'method':<6} {'n':>4} {'median px':>10} {'p90 px':>8} {'max px':>8} "
          f"{'unreliable':>10} {'max reliable':>12} {'ms/pair':>8}")
    for (cond, method), r in rows.items():
        e = np.array(r["err"])
        mr = f"{max(r['rel_err']):.2f}" if r["rel_err"] else "-"
        print(f"{cond:<17} {method:<6} {len(e):>4} {np.median(e):>10.3f} {np.percentile(e, 90):>8.3f} "
              f"{e.max():>8.2f} {r['unrel']:>10d} {mr:>12} {1000 * np.median(r['t']):>8.1f}")


def gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)


def photometric(fa, fb, movers_a, movers_b, H) -> float:
    """Mean |gray(B) - gray(warp(A))| over pixels of B covered by A, movers of either frame excluded."""
    h, w = fb.shape[:2]
    wa = em.warp_map(gray(fa), H, (h, w), nodata=np.nan)
    wm = em.warp_map(movers_a.astype(np.uint8), H, (h, w), nodata=0) > 0
    valid = np.isfinite(wa) & ~movers_b & ~wm
    return float(np.abs(wa[valid] - gray(fb)[valid]).mean())


def bench_photometric(root: Path, methods: list[str], timing_prior: dict):
    img_dir, mask_dir = root / "images", root / "masks"
    files = sorted(img_dir.glob("*.jpg"))
    seqs: dict[str, list[Path]] = {}
    for f in files:
        seqs.setdefault(f.stem.split("_")[0], []).append(f)
    kernel = np.ones((11, 11), np.uint8)  # 5-px margin: masks miss shadows and blurred outlines
    res = {m: [] for m in ["identity"] + methods}
    unrel = {m: 0 for m in methods}
    resets = {m: 0 for m in methods}
    for seq, fs in seqs.items():
        frames = [read_image(f) for f in fs]
        movers = [cv2.dilate(np.isin(read_label_image(mask_dir / (f.stem + ".png")), MOVER_IDS).astype(np.uint8),
                             kernel) > 0 for f in fs]
        for m in methods:
            ego = em.EgoMotion(method=m)
            for i, (fr, mv) in enumerate(zip(frames, movers)):
                c0, w0 = time.process_time(), time.perf_counter()
                motion = ego.update(fr, mv)
                H, info = motion.H_prev_to_cur, motion.info
                cpu, wall = time.process_time() - c0, time.perf_counter() - w0
                if i == 0:
                    continue
                timing_prior.setdefault(m, []).append((wall, cpu))
                unrel[m] += not info.reliable
                # An unreliable step returns the identity: scored as such (no alignment).
                res[m].append(photometric(frames[i - 1], fr, movers[i - 1], mv, H))
            resets[m] += ego.resets
        for i in range(1, len(frames)):
            res["identity"].append(photometric(frames[i - 1], frames[i], movers[i - 1], movers[i], np.eye(3)))
    ident = np.array(res["identity"])
    print(f"\n(b) photometric alignment on consecutive AeroScapes frames ({len(ident)} pairs, 4 sequences): "
          "mean |gray difference| (0-255) over the overlap, GT movers excluded; EgoMotion.update with prior")
    print(f"{'method':<9} {'mean':>7} {'median':>7} {'p90':>7} {'better than identity':>21} {'unreliable':>10} "
          f"{'resets':>6}")
    for m, v in res.items():
        v = np.array(v)
        better = "" if m == "identity" else f"{int((v < ident).sum())}/{len(v)}"
        print(f"{m:<9} {v.mean():>7.2f} {np.median(v):>7.2f} {np.percentile(v, 90):>7.2f} {better:>21} "
              f"{'' if m == 'identity' else unrel[m]:>10} {'' if m == 'identity' else resets[m]:>6}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=40, help="frames per dataset for (a)")
    ap.add_argument("--methods", default="ncc,hybrid,orb,sift")
    ap.add_argument("--threads", type=int, default=2, help="cv2.setNumThreads")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip", default="", help="comma list of sections to skip: a,b")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    methods = [m for m in args.methods.split(",") if m]
    root = data_root()
    if not root.is_dir():
        print(f"real data not found at {root} (set SAFELAND_DATA); nothing to benchmark")
        return 1
    print(f"OpenCV {cv2.__version__}, cv2 threads {cv2.getNumThreads()}, CPU cores {os.cpu_count()}, "
          f"working width {em.EstimatorConfig().work_width_px} px")
    timing, timing_prior = {}, {}
    skip = set(args.skip.split(","))
    if "a" not in skip:
        bench_corners("AeroScapes", sorted((root / "aeroscapes" / "images").glob("*.jpg")), methods, args.n,
                      args.seed, timing)
        bench_corners("Semantic Drone", sorted((root / "semantic_drone" / "images").glob("*.jpg")), methods,
                      args.n, args.seed + 1, timing)
    if "b" not in skip:
        bench_photometric(root / "aeroscapes", methods, timing_prior)
    load = os.getloadavg()
    print(f"\n(c) time per 1280x720 pair (RGB in, gray conversion and downscaling included), "
          f"{cv2.getNumThreads()} cv2 threads; load average {load[0]:.1f} / {load[1]:.1f} on {os.cpu_count()} cores "
          "(wall time counts other processes' load; process CPU time does not, and sums all threads)")
    print(f"{'method':<7} {'mode':<28} {'n':>5} {'wall med ms':>11} {'wall mean':>9} {'CPU mean ms':>11} "
          f"{'pairs/s wall':>12} {'pairs/s CPU':>11}")
    for label, tab in (("single, no prior (a)", timing), ("EgoMotion.update, prior (b)", timing_prior)):
        for m, t in tab.items():
            t = np.array(t)
            w, c = t[:, 0], t[:, 1]
            print(f"{m:<7} {label:<28} {len(t):>5} {1000 * np.median(w):>11.1f} {1000 * w.mean():>9.1f} "
                  f"{1000 * c.mean():>11.1f} {1.0 / w.mean():>12.1f} {1.0 / max(c.mean(), 1e-9):>11.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
