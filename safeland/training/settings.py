"""Checks and overrides of YAML training configs, shared by every task's config (safety, detect, forecast)."""

from __future__ import annotations

import copy

import yaml

from safeland.errors import SafelandError


def check_settings(cfg: dict, ranges: dict, source: str = "") -> None:
    """Raise one SafelandError naming the first setting of `ranges` (dotted keys) that is not a finite number
    in its range (a bool is not a number; a missing key is not checked)."""
    import math

    for key, (lo, hi, integer, optional) in ranges.items():
        node = cfg
        for part in key.split("."):
            node = node.get(part, KeyError) if isinstance(node, dict) else KeyError
        if node is KeyError or (node is None and optional):
            continue
        lo_open = isinstance(lo, tuple)
        lo = lo[0] if lo_open else lo
        kind = "an integer" if integer else "a number"
        want = f"{kind} {'>' if lo_open else '>='} {lo:g}" + ("" if hi is None else f" and <= {hi:g}")
        ok = (isinstance(node, int) if integer else isinstance(node, (int, float))) and not isinstance(node, bool)
        ok = ok and math.isfinite(node) and (node > lo if lo_open else node >= lo) and (hi is None or node <= hi)
        if not ok:
            raise SafelandError(f"{source}{key} must be {want}{' (or null)' if optional else ''}, got {node!r}; "
                                "fix the config or its --set")

def apply_overrides(config: dict, overrides: list[str] | None) -> dict:
    """Apply `key.sub=value` overrides (values parsed as YAML: numbers, booleans, lists, null)."""
    config = copy.deepcopy(config)
    for item in overrides or []:
        if "=" not in item:
            raise SafelandError(f"--set {item!r}: expected KEY=VALUE, e.g. --set train.epochs=3")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise SafelandError(f"--set {item!r}: the value is not valid YAML") from None
        node = config
        parts = key.strip().split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                node[p] = {}
            node = node[p]
        node[parts[-1]] = value
    return config
