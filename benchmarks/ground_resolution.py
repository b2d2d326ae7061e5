"""The ground resolution of every training set, and the error of the estimate where the truth is known.

    python benchmarks/ground_resolution.py [--data ../shared/data]

Prints (1) the label-size estimate (`safeland.labels.sizes`: 4.5 m cars, 0.5 m people) on the simulator's
frames against their exact ground resolution, (2) each segmentation set's estimate (AeroScapes per sequence,
Semantic Drone pooled) and Mid-Air's from its depth maps (exact: z-depth x 2 tan(45 deg) / 1024 on ground pixels),
(3) the detection sets' estimate from their boxes (a car box's long side, a person box's short side).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from safeland.labels.sizes import OBJECT_LENGTH_M, estimate_gsd  # noqa: E402

DATA = Path(os.environ.get("SAFELAND_DATA", ROOT.parent / "shared" / "data"))
MIDAIR_HFOV_DEG = 90.0


def simulator_error() -> None:
    from safeland.sim import simulate_sequence

    print("| simulator altitude m | true m/px | estimated m/px (4 flights) | error % (median) |")
    print("|---|---|---|---|")
    for alt in (10, 20, 40, 80):
        est, true = [], None
        for seed in range(4):
            sc = simulate_sequence(seed=seed, n_frames=4, size_px=(1024, 768), altitude_m=alt, hfov_deg=70,
                                   n_people=12, n_cars=6)
            true = sc.frames[0].camera.gsd_m()
            e = estimate_gsd([f.class_ids for f in sc.frames], "sim")
            if e.gsd_m is not None:
                est.append(e.gsd_m)
        err = 100 * (np.median(est) / true - 1) if est else float("nan")
        print(f"| {alt} | {true:.4f} | {', '.join(f'{g:.4f}' for g in est)} | {err:+.1f} |")


def segmentation_sets(data: Path) -> None:
    from safeland.training.datasets import create_reader
    from safeland.training.datasets.torch_dataset import load_depth_m

    print("\n| set | group | images | objects (kind) | median px | m/px (native) |")
    print("|---|---|---|---|---|---|")
    for name, label_map, key in (("aeroscapes", "aeroscapes", lambda s: s.id.split("_")[0]),
                                 ("semantic_drone", "semantic_drone", lambda s: "all")):
        reader = create_reader(name, data / name)
        groups: dict[str, list] = {}
        for s in reader.all_samples():
            groups.setdefault(key(s), []).append(s)
        for group, samples in sorted(groups.items()):
            e = estimate_gsd([s.mask_path for s in samples], label_map)
            gsd = "none measured" if e.gsd_m is None else f"{e.gsd_m:.4f}"
            print(f"| {name} | {group} | {len(samples)} | {e.objects} ({e.kind}) | "
                  f"{e.median_px or float('nan'):.1f} | {gsd} |")
    reader = create_reader("midair", data / "midair")
    per_px = []
    for s in reader.all_samples():
        depth = load_depth_m(s)
        ground = np.isfinite(depth) & (depth < 1000)  # sky reads as tens of km
        w = depth.shape[1]
        per_px.append(np.median(depth[ground]) * 2 * np.tan(np.radians(MIDAIR_HFOV_DEG / 2)) / w)
    print(f"| midair | all (depth: exact) | {len(per_px)} | - | - | {np.median(per_px):.4f} "
          f"(images {np.min(per_px):.3f} to {np.max(per_px):.3f}) |")


def detection_sets(data: Path) -> None:
    print("\n| set | images | boxes (kind) | median box side px | m/px (native) |")
    print("|---|---|---|---|---|")
    sets = (("cats_cars", "car"), ("car_lot", "car"), ("sar_beaches", "person"), ("tiny_people", "person"))
    for name, kind in sets:
        path = data / "detection" / name / "instances.json"
        if not path.is_file():
            print(f"| {name} | missing | | | |")
            continue
        coco = json.loads(path.read_text())
        wh = np.array([a["bbox"][2:4] for a in coco["annotations"]], float).reshape(-1, 2)
        side = wh.max(1) if kind == "car" else wh.min(1)
        med = float(np.median(side))
        print(f"| {name} | {len(coco['images'])} | {len(wh)} ({kind}) | {med:.1f} | "
              f"{OBJECT_LENGTH_M[kind] / med:.4f} |")
    boxes = data / "semantic_drone" / "person_boxes.json"
    if boxes.is_file():
        coco = json.loads(boxes.read_text())
        wh = np.array([a["bbox"][2:4] for a in coco["annotations"]], float).reshape(-1, 2)
        med = float(np.median(wh.min(1)))
        print(f"| semantic_drone persons | {len(coco['images'])} | {len(wh)} (person) | {med:.1f} | "
              f"{OBJECT_LENGTH_M['person'] / med:.4f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    args = ap.parse_args()
    simulator_error()
    segmentation_sets(Path(args.data))
    detection_sets(Path(args.data))


if __name__ == "__main__":
    main()
