"""Fuzzing `safeland detect-eval`'s COCO reader: random mutations of a valid small COCO file (types, nulls,
NaN and infinities, missing and extra keys, wrapping, deep nesting, huge numbers, truncation). Each mutated
file either loads, and then gives pycocotools a ground truth it scores, or raises one SafelandError of one
line that names the file; never another exception.

SAFELAND_FUZZ_COCO sets the number of files (default 300); docs/reliability.md quotes the figures of a run.
"""

from __future__ import annotations

import copy
import json
import math
import os
import random
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from safeland.errors import SafelandError

N_CASES = int(os.environ.get("SAFELAND_FUZZ_COCO", "300"))
DEEP = "__deep__"


def valid_doc() -> dict:
    return {"info": {"description": "fuzz"},
            "images": [{"id": 1, "file_name": "a.png", "width": 60, "height": 40},
                       {"id": 2, "file_name": "b.png", "width": 60, "height": 40},
                       {"id": "c", "file_name": "c.png"}],
            "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 2, 10, 10], "iscrowd": 0,
                             "area": 100},
                            {"id": 2, "image_id": 2, "category_id": 2, "bbox": [5.5, 5, 20, 10.25]},
                            {"id": 3, "image_id": 2, "category_id": 3, "bbox": [50, 30, 20, 20]},
                            {"id": 4, "image_id": 1, "category_id": 1, "bbox": [0, 0, 9, 9], "iscrowd": 1},
                            {"id": 5, "image_id": "c", "category_id": 2, "bbox": [3, 3, 4, 4]}],
            "categories": [{"id": 1, "name": "person"}, {"id": 2, "name": "car"}, {"id": 3, "name": "tree"}]}


ODD_VALUES = [None, "", "x", "12", "a.png", math.nan, math.inf, -math.inf, -1, 0, 1, 2.5, 1e308, -1e308, 1e-320,
              True, False, [], {}, [1, 2], [1, 2, 3, 4], [[1, 2, 3, 4]], {"id": 1}, "1,2,3,4", DEEP, 10 ** 18]


def _nodes(x, path=()):
    """Every (container, key) below `x`."""
    out = []
    if isinstance(x, dict):
        for k, v in x.items():
            out.append((x, k))
            out.extend(_nodes(v))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            out.append((x, i))
            out.extend(_nodes(v))
    return out


def mutate(rng: random.Random, doc) -> tuple[object, list[str]]:
    """1 to 3 structural mutations of `doc`; returns the new document and what was done."""
    doc = copy.deepcopy(doc)
    done = []
    for _ in range(rng.randint(1, 3)):
        nodes = _nodes(doc)
        if not nodes or rng.random() < 0.04:
            doc = rng.choice([[], None, "coco", 5, [doc], {"images": doc}])
            done.append("top")
            continue
        parent, key = rng.choice(nodes)
        op = rng.choice(["replace", "replace", "replace", "delete", "wrap", "duplicate", "add_key"])
        if op == "replace":
            parent[key] = copy.deepcopy(rng.choice(ODD_VALUES))
        elif op == "delete":
            del parent[key]
        elif op == "wrap":
            parent[key] = [parent[key]] if rng.random() < 0.5 else {"value": parent[key]}
        elif op == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
        elif isinstance(parent, dict):
            parent[rng.choice(["id", "bbox", "width", "height", "file_name", "image_id", "category_id", "name",
                               "iscrowd", "extra"])] = copy.deepcopy(rng.choice(ODD_VALUES))
        done.append(op)
    return doc, done


def render(rng: random.Random, doc) -> bytes:
    """JSON text of a mutated document, sometimes corrupted as text (truncated, a huge number)."""
    text = json.dumps(doc, allow_nan=True)
    text = text.replace(json.dumps(DEEP), "[" * 50_000 + "]" * 50_000)
    r = rng.random()
    if r < 0.08:
        text = text[:rng.randrange(len(text) + 1)]
    elif r < 0.12:
        text = text.replace("10", "1" + "0" * 5000, 1)
    elif r < 0.15:
        text = text.replace('"a.png"', '"a\\ud800.png"')
    return text.encode("utf-8", "surrogatepass")


@pytest.fixture(scope="module")
def images(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("coco")
    (root / "images").mkdir()
    for name in ("a.png", "b.png", "c.png"):
        Image.fromarray(np.full((40, 60, 3), 90, np.uint8)).save(root / "images" / name)
    return root


def _use(samples) -> None:
    """What `detect-eval` does with the samples: sizes from the images where the file has none, the
    ground truth for pycocotools, scored against itself."""
    pytest.importorskip("pycocotools")
    from safeland.dynamic.detect.evaluate import coco_ground_truth, coco_scores
    from safeland.training.datasets import detection
    from safeland.io import check_images

    for s, (w, h) in zip(samples, check_images([s.image_path for s in samples])):
        if (s.width is None or s.height is None) and hasattr(detection, "fit_to_image"):
            detection.fit_to_image(s, w, h)
    gt = coco_ground_truth(samples)
    if not gt["annotations"]:
        return
    results = [{"image_id": a["image_id"], "category_id": a["category_id"], "bbox": a["bbox"], "score": 0.9}
               for a in gt["annotations"]]
    m = coco_scores(gt, results)
    assert m["map50"] > 0.99, m


def test_mutated_coco_files_load_or_raise_one_safeland_error(images):
    from safeland.training.datasets.detection import read_coco

    rng = random.Random(32)
    outcomes: Counter = Counter()
    defects: list[str] = []
    kinds: Counter = Counter()  # exception type -> files that escaped with it
    for case in range(N_CASES):
        doc, done = mutate(rng, valid_doc())
        path = images / f"case{case}.json"
        path.write_bytes(render(rng, doc))
        try:
            samples = read_coco(path)
            outcomes["loaded"] += 1
            try:
                _use(samples)
            except SafelandError as exc:
                assert len(str(exc).splitlines()) == 1
                outcomes["refused later"] += 1
        except SafelandError as exc:
            msg = str(exc)
            if len(msg.splitlines()) != 1 or str(path) not in msg:
                defects.append(f"case {case} {done}: message {msg!r}")
            outcomes["refused"] += 1
        except Exception as exc:  # noqa: BLE001 - the defects this test looks for
            defects.append(f"case {case} {done}: {type(exc).__name__}: {str(exc)[:120]}")
            outcomes["defect"] += 1
            kinds[type(exc).__name__] += 1
        path.unlink()
    print(f"\nCOCO fuzz: {N_CASES} files tried: {dict(outcomes)}; defects {len(defects)} {dict(kinds)}")
    for d in defects[:20]:
        print("  ", d)
    assert not defects, f"{len(defects)} of {N_CASES} mutated COCO files escaped: " + "; ".join(defects[:5])
    assert outcomes["loaded"] and outcomes["refused"]
