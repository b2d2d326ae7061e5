"""Fuzzing `safeland train` configs (issue 32): random mutations of the shipped safety, detect and forecast configs
(keys misspelt, dropped or added; values of another type, out of range or not finite; sections and data entries
replaced by scalars; `--set` overrides with random paths and YAML values) must each load or be refused with one
SafelandError of one line; never another exception. A key that no schema knows must always be refused.

    SAFELAND_FUZZ_CONFIGS=3000 pytest -q -s tests/test_fuzz_train_configs.py     # more inputs (default 300)
"""

from __future__ import annotations

import copy
import math
import os
import random
import time
from collections import Counter
from pathlib import Path

import yaml

from safeland.errors import SafelandError
from safeland.training.config import load_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SOURCES = ("default.yaml", "detect_default.yaml", "forecast.yaml", "finetune_lite1.yaml")
N_INPUTS = int(os.environ.get("SAFELAND_FUZZ_CONFIGS", "300"))
SEED = int(os.environ.get("SAFELAND_FUZZ_SEED", "32"))

VALUES = [None, True, False, 0, 1, -1, 3, 13, 2 ** 40, -(10 ** 12), 0.5, 2.5, -0.5, 1e30, -1e30, math.nan, math.inf,
          -math.inf, "", "x", "1e3", "adam", "ranks", "eth", [], [1, 2], [0.5, 2.0], [2.0, 0.5], ["a"], ["a", 1],
          [None], [[1]], {}, {"a": 1}, {"dataset": "aeroscapes"}, [{"a": 1}], [{"dataset": 5}], [1, {"set": 2}]]
YAML_VALUES = ["5", "-1", "0", "x", "[1, 2]", "{a: 1}", "null", ".nan", ".inf", "1.0e+30", "[{dataset: x}]",
               "[{dataset: aeroscapes, repeat: -3}]", "true", "''", "[", "{", "[[1]]", "2024-01-01", "0x10", "~"]


def _paths(node, prefix=()):
    """Every key path of a config: tuples of dict keys and list indices."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            if isinstance(v, (dict, list)):
                yield prefix + (i,)
                yield from _paths(v, prefix + (i,))


def _parent(cfg, path):
    node = cfg
    for p in path[:-1]:
        node = node[p]
    return node


def known_names() -> set[str]:
    """Every key name of the defaults of every task and of data entries (a typo that hits one is no typo)."""
    from safeland.training.config import DEFAULT_CONFIG
    from safeland.training.forecast import FORECAST_DEFAULTS

    def names(node):
        for k, v in node.items():
            yield k
            if isinstance(v, dict):
                yield from names(v)

    return set(names(DEFAULT_CONFIG)) | set(names(FORECAST_DEFAULTS)) | ENTRY_NAMES


ENTRY_NAMES = {"dataset", "set", "root", "split", "scheme", "label_map", "repeat", "resize_px", "margin_px",
               "margin_sigma_px", "haze_fraction", "ground_scale", "vflip", "names", "json", "images", "base",
               "out_dir", "full_frame_px", "eth_ucy", "sdd", "scene", "exclude_scene", "phases", "val_phases", "labels"}


def _typo(rng: random.Random, word: str) -> str:
    word = str(word)
    i = rng.randrange(max(len(word), 1))
    how = rng.choice(["swap", "drop", "double", "change", "case"])
    if how == "swap" and len(word) > 1:
        i = min(i, len(word) - 2)
        return word[:i] + word[i + 1] + word[i] + word[i + 2:]
    if how == "drop" and len(word) > 1:
        return word[:i] + word[i + 1:]
    if how == "double":
        return word[:i] + word[i:i + 1] * 2 + word[i + 1:]
    if how == "case":
        return word.upper()
    return word[:i] + rng.choice("aeiouxz_") + word[i + 1:]


def mutate(rng: random.Random, cfg: dict) -> tuple[dict, list[str], str, bool]:
    """One random malformed config: (config, --set overrides, kind of mutation, must it be refused?)."""
    cfg = copy.deepcopy(cfg)
    paths = list(_paths(cfg))
    kind = rng.choice(["typo", "unknown", "retype", "retype", "delete", "section", "entry", "set", "set", "many"])
    overrides: list[str] = []
    planted: set[str] = set()  # keys no schema knows: the config must be refused while one of them is in it
    for _ in range(rng.randint(2, 4) if kind == "many" else 1):
        step = rng.choice(["typo", "unknown", "retype", "delete", "section", "entry", "set"]) if kind == "many" else kind
        path = rng.choice(paths)
        parent = _parent(cfg, path)
        if step == "typo" and isinstance(path[-1], str) and path[-1] in parent:
            typo = _typo(rng, path[-1])
            parent[typo] = parent.pop(path[-1])
            if typo not in known_names():
                planted.add(typo)
        elif step == "unknown" and isinstance(_parent(cfg, path + ("x",)), dict):
            node = _parent(cfg, path + ("x",))
            name = f"zz_{rng.randrange(10 ** 6)}"
            planted.add(name)
            node[name] = rng.choice(VALUES)
        elif step == "retype" and path[-1] in (parent if isinstance(parent, dict) else range(len(parent))):
            parent[path[-1]] = copy.deepcopy(rng.choice(VALUES))
        elif step == "delete" and isinstance(parent, dict) and path[-1] in parent:
            del parent[path[-1]]
        elif step == "section":
            cfg[rng.choice(["model", "train", "data", "val", "loss", "obs", "task", "out_dir"])] = \
                copy.deepcopy(rng.choice(VALUES))
        elif step == "entry" and isinstance(cfg.get("data"), dict) and isinstance(cfg["data"].get("train"), list) \
                and cfg["data"]["train"]:
            entries = cfg["data"]["train"]
            i = rng.randrange(len(entries))
            if rng.random() < 0.3 or not isinstance(entries[i], dict):
                entries[i] = copy.deepcopy(rng.choice(VALUES))
            else:
                key = rng.choice(["dataset", "set", "root", "split", "scheme", "label_map", "repeat", "resize_px",
                                  "margin_px", "haze_fraction", "ground_scale", "vflip", "names", "json",
                                  _typo(rng, "repeat")])
                entries[i][key] = copy.deepcopy(rng.choice(VALUES))
        elif step == "set":
            keys = [str(p) for p in path if isinstance(p, str)] or ["train"]
            if rng.random() < 0.3:
                keys.append(rng.choice(["x", "epochs", _typo(rng, keys[-1])]))
            overrides.append(f"{'.'.join(keys)}={rng.choice(YAML_VALUES)}")
        paths = list(_paths(cfg)) or [("train",)]
    from safeland.training.settings import apply_overrides

    try:  # the keys still there once the overrides are applied, outside the open kwargs mappings
        must_refuse = _holds_key(apply_overrides(cfg, overrides), planted)
    except SafelandError:
        must_refuse = True
    return cfg, overrides, kind, must_refuse


def _holds_key(node, names: set[str]) -> bool:
    if isinstance(node, dict):
        return any(k in names or (k != "kwargs" and _holds_key(v, names)) for k, v in node.items())
    return isinstance(node, list) and any(_holds_key(v, names) for v in node)


NULL_OFF = {"train.ckpt_every_steps", "train.grad_clip"}  # null turns these off in a safety or detect run


def _kind(value) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, (int, float)):
        return "number"
    return type(value).__name__


def wrong_types(cfg: dict) -> list[str]:
    """Settings of a loaded config whose type differs from that of their default (a default of None says
    nothing): an independent check that what load_config returns is what the training code reads."""
    from safeland.training.config import DEFAULT_CONFIG
    from safeland.training.forecast import FORECAST_DEFAULTS

    def walk(default: dict, node, prefix: str):
        if not isinstance(node, dict):
            yield prefix.rstrip(".")
            return
        for key, d in default.items():
            if key in node and d is not None and key != "kwargs":
                if isinstance(d, dict):
                    yield from walk(d, node[key], f"{prefix}{key}.")
                elif _kind(node[key]) != _kind(d) and not (node[key] is None and f"{prefix}{key}" in NULL_OFF):
                    yield f"{prefix}{key}={node[key]!r}"

    return list(walk(FORECAST_DEFAULTS if cfg.get("task") == "forecast" else DEFAULT_CONFIG, cfg, ""))


def test_random_malformed_configs_load_or_are_refused_in_one_line(tmp_path):
    rng = random.Random(SEED)
    originals = {name: yaml.safe_load((CONFIGS / name).read_text()) for name in SOURCES}
    tried, outcome, failures = Counter(), Counter(), []
    slowest = 0.0
    for n in range(N_INPUTS):
        name = rng.choice(SOURCES)
        cfg, overrides, kind, must_refuse = mutate(rng, originals[name])
        path = tmp_path / f"{n:05d}_{name}"
        if "base" in cfg:  # the base is found beside the config, as in configs/
            cfg["base"] = str(CONFIGS / str(cfg["base"])) if isinstance(cfg["base"], str) else cfg["base"]
        path.write_text(yaml.safe_dump(cfg, allow_unicode=True))
        tried[kind] += 1
        t0 = time.perf_counter()
        try:
            loaded = load_config(path, overrides)
        except SafelandError as exc:
            message = str(exc)
            outcome["refused"] += 1
            if "\n" in message or not (str(path) in message or "--set" in message):
                failures.append((path.name, overrides, f"message: {message}"))
        except Exception as exc:  # noqa: BLE001 - what the test is looking for
            outcome["other exception"] += 1
            failures.append((path.name, overrides, f"{type(exc).__name__}: {exc}"))
        else:
            outcome["loaded"] += 1
            if must_refuse:
                failures.append((path.name, overrides, "an unknown key was accepted"))
            elif wrong_types(loaded):
                failures.append((path.name, overrides, f"loaded with wrong types: {wrong_types(loaded)}"))
            else:  # what a run writes as its config.yaml loads again to the same config (a resume reads it)
                again = tmp_path / f"{n:05d}_again.yaml"
                again.write_text(yaml.safe_dump(loaded))
                try:
                    same = load_config(again) == loaded
                except Exception as exc:  # noqa: BLE001
                    same = f"{type(exc).__name__}: {exc}"
                if same is not True:
                    failures.append((path.name, overrides, f"its config.yaml does not load to it ({same})"))
        slowest = max(slowest, time.perf_counter() - t0)
    print(f"\nfuzzed train configs: {N_INPUTS} inputs ({dict(tried)}), {dict(outcome)}, slowest {slowest:.3f} s, "
          f"{len(failures)} failures {dict(Counter(why.split(':')[0].split(' (')[0] for _, _, why in failures))}")
    assert sum(tried.values()) == N_INPUTS and slowest < 3.0
    assert not failures, "\n".join(f"{p} {o}: {why}" for p, o, why in failures[:15])
