"""Checks and overrides of YAML training configs, shared by every task's config (safety, detect, forecast).

A task's schema is two tables of dotted keys: its SETTING_RANGES (numbers: lowest, highest, integer?, None
allowed?) and its SETTING_TYPES (every other setting: a `Kind`, or `Entries` for a list of data entries, each
entry checked against tables of its own). Together they name every key the task knows: a key they do not name
is refused with the nearest known name (`check_schema`). A section is any prefix of a known key and must be a
mapping; a `KWARGS` mapping (model and loss arguments) is open, since the model registry checks its names
against the constructor's signature.
"""

from __future__ import annotations

import copy
import difflib
import math
from typing import Callable, NamedTuple

import yaml

from safeland.errors import SafelandError, one_line

FIX = "fix the config or its --set"


def config_error(source: str, text: str) -> SafelandError:
    """The one sentence of a bad config: '<source>: <text>; fix the config or its --set'."""
    return SafelandError(f"{source}: {text}; {FIX}" if source else f"{text}; {FIX}")


def shown(value, limit: int = 60) -> str:
    """A config value as a message quotes it: its repr, on one line, cut at `limit` characters."""
    return one_line(repr(value), limit)


class Kind(NamedTuple):
    """What one setting may hold: `what` says it in a message ("a string"), `ok` checks a value."""
    what: str
    ok: Callable[[object], bool]


class Entries(NamedTuple):
    """A list of data entries (mappings) with their own key tables; `required` keys must be in each entry."""
    types: dict
    ranges: dict
    required: tuple[str, ...]
    example: str


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _positive_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v > 0


STRING = Kind("a string", lambda v: isinstance(v, str))
NAME = Kind("a string (not empty)", lambda v: isinstance(v, str) and v.strip() != "")
BOOL = Kind("true or false", lambda v: isinstance(v, bool))
STRINGS = Kind("a list of strings", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v))
KWARGS = Kind("a mapping of keyword arguments (or null)",
              lambda v: v is None or (isinstance(v, dict) and all(isinstance(k, str) for k in v)))
SIZE_PX = Kind("a positive integer or [height, width] in pixels (or null)",
               lambda v: v is None or _positive_int(v) or (isinstance(v, list) and len(v) == 2
                                                           and all(_positive_int(x) for x in v)))
ANY = Kind("anything", lambda v: True)  # known, and checked where it is read (e.g. data.ground_scale)


def optional(kind: Kind) -> Kind:
    """`kind`, or null."""
    return Kind(f"{kind.what} (or null)", lambda v: v is None or kind.ok(v))


def one_of(*choices: str, fold_case: bool = False) -> Kind:
    """One of the strings `choices` (in any case with `fold_case`)."""
    quoted = [f"'{c}'" for c in choices]
    what = " or ".join(quoted) if len(quoted) == 2 else "one of " + ", ".join(quoted)
    return Kind(what, lambda v: isinstance(v, str) and (v.lower() if fold_case else v) in choices)


def number_range_pair(low_open: float = 0.0) -> Kind:
    """[lo, hi], two finite numbers with low_open < lo <= hi (or null)."""
    return Kind(f"[lo, hi] with {low_open:g} < lo <= hi (or null)",
                lambda v: v is None or (isinstance(v, list) and len(v) == 2 and all(_number(x) for x in v)
                                        and low_open < v[0] <= v[1]))


def _lookup(cfg: dict, key: str):
    node = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return KeyError
        node = node[part]
    return node


def _unknown_keys(source: str, where: str, unknown: list, siblings: list[str], known: set[str]) -> SafelandError:
    """One sentence naming the unknown keys of one section and, for each, the nearest known name."""
    hints = []
    for key in unknown:
        near = difflib.get_close_matches(str(key), siblings, n=1)
        if not near:  # the name of a setting of another section (train.crop_px -> data.crop_px)
            near = sorted(k for k in known if k.rsplit(".", 1)[-1] == str(key))[:1]
        if near:
            hints.append(f"'{near[0]}'" + (f" for {str(key)!r}" if len(unknown) > 1 else ""))
    names = sorted(str(k) for k in unknown)
    hint = f" (did you mean {', '.join(hints)}?)" if hints else \
        f" (known: {', '.join(repr(s) for s in sorted(siblings))})"
    return config_error(source, f"unknown {where + ' ' if where else ''}key(s) {names}{hint}")


def check_schema(cfg: dict, types: dict, ranges: dict, source: str = "", at: str = "") -> None:
    """Raise one SafelandError for the first key of `cfg` that the tables do not know (naming the nearest
    known one), the first section that is not a mapping, the first setting of the wrong type, or the first
    number out of its range (`check_settings`). `at` names where `cfg` sits, e.g. "data.train[0]"."""
    known = set(types) | set(ranges)
    sections = {k.rsplit(".", i)[0] for k in known for i in range(1, k.count(".") + 1)}

    def name(key: str) -> str:
        return f"{at}.{key}" if at else key

    def walk(node: dict, prefix: str) -> None:
        siblings = sorted({k[len(prefix):].split(".")[0] for k in known if k.startswith(prefix)})
        unknown = [k for k in node if f"{prefix}{k}" not in known and f"{prefix}{k}" not in sections]
        if unknown:
            raise _unknown_keys(source, name(prefix.rstrip(".")) if prefix else at, unknown, siblings, known)
        for key, value in node.items():
            if f"{prefix}{key}" in sections:
                if not isinstance(value, dict):
                    raise config_error(source, f"{name(prefix + key)} must be a mapping of settings, got "
                                               f"{shown(value)}")
                walk(value, f"{prefix}{key}.")

    walk(cfg, "")
    for key, kind in types.items():
        value = _lookup(cfg, key)
        if value is KeyError:
            continue
        if isinstance(kind, Entries):
            check_entries(value, name(key), kind, source)
        elif not kind.ok(value):
            raise config_error(source, f"{name(key)} must be {kind.what}, got {shown(value)}")
    check_settings(cfg, ranges, source=(f"{source}: " if source else "") + (f"{at}." if at else ""))


def check_entries(entries, key: str, spec: Entries, source: str) -> None:
    """A list of data entries (null = none), each a mapping with the keys and values `spec` allows."""
    if entries is None:
        return
    if not isinstance(entries, list):
        raise config_error(source, f"{key} must be a list of entries such as {spec.example}, got {shown(entries)}")
    for i, entry in enumerate(entries):
        where = f"{key}[{i}]"
        if not isinstance(entry, dict):
            raise config_error(source, f"{where} must be a mapping such as {spec.example}, got {shown(entry)}")
        check_schema(entry, spec.types, spec.ranges, source, at=where)
        missing = [r for r in spec.required if r not in entry]
        if missing:
            raise config_error(source, f"{where} needs a '{missing[0]}', e.g. {spec.example}")


def check_settings(cfg: dict, ranges: dict, source: str = "") -> None:
    """Raise one SafelandError naming the first setting of `ranges` (dotted keys) that is not a finite number
    in its range (a bool is not a number; a missing key is not checked)."""
    for key, (lo, hi, integer, optional_) in ranges.items():
        node = _lookup(cfg, key)
        if node is KeyError or (node is None and optional_):
            continue
        lo_open = isinstance(lo, tuple)
        lo = lo[0] if lo_open else lo
        kind = "an integer" if integer else "a number"
        want = f"{kind} {'>' if lo_open else '>='} {lo:g}" + ("" if hi is None else f" and <= {hi:g}")
        ok = (isinstance(node, int) if integer else isinstance(node, (int, float))) and not isinstance(node, bool)
        ok = ok and math.isfinite(node) and (node > lo if lo_open else node >= lo) and (hi is None or node <= hi)
        if not ok:
            raise SafelandError(f"{source}{key} must be {want}{' (or null)' if optional_ else ''}, got "
                                f"{shown(node)}; {FIX}")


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
        if parts[0] == "base":
            raise SafelandError(f"--set {item!r}: a base config is read with the file, before --set applies; "
                                "write base: in the config file")
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                node[p] = {}
            node = node[p]
        node[parts[-1]] = value
    return config
