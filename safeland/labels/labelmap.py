"""Label maps: which dataset class gets which safety rank and grade.

A label map lists the classes of one dataset (name, id in id-masks, colour in RGB masks) with their
Table 4.1 rank and section 3.2.1 grade, plus the classes or ids to ignore (excluded from training and
metrics, rank 255). Built-in maps are JSON files in `safeland/labels/maps/`; users pass their own JSON,
YAML or TOML file with the same fields:

    {"name": "mymap",
     "classes": [{"name": "road", "id": 1, "color": [128, 64, 128], "rank": 3}, ...],
     "ignore": [0]}

`grade` (0 unsafe, 1 moderately safe, 2 safe) is optional and derived from `rank` when absent.
A built-in file may also name `"extends": "<map>"` to reuse another map's classes with its own `ignore`.
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from safeland.errors import SafelandError, one_line
from safeland.labels.scales import RANK_TO_GRADE

MAPS_DIR = Path(__file__).resolve().parent / "maps"
# Value written to lookup tables for ids/colours that no class defines; never a valid rank, grade or IGNORE.
UNKNOWN = 254


@dataclass(frozen=True)
class LabelClass:
    """One dataset class.

    Attributes:
        name: class name as the dataset spells it.
        id: value of the class in single-channel id masks (>= 0).
        color: (r, g, b) 0..255 of the class in colour masks, or None when the dataset has no palette.
        rank: ordinal safety rank 0 (very unsafe) .. 4 (very safe), thesis Table 4.1.
        grade: continuous-scale grade 0 (unsafe), 1 (moderately safe), 2 (safe), thesis section 3.2.1.
    """

    name: str
    id: int
    color: tuple[int, int, int] | None
    rank: int
    grade: int


@dataclass
class LabelMap:
    """A dataset's classes and the ids to ignore.

    Attributes:
        name: map name (registry key for built-ins).
        classes: the classes, ids unique, colours unique where given.
        ignore: class ids whose pixels get rank 255 (excluded from training and metrics).
        description, source: free text: what the map is and where its ids, colours and ranks come from.
    """

    name: str
    classes: list[LabelClass]
    ignore: frozenset[int] = field(default_factory=frozenset)
    description: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        self.ignore = frozenset(int(i) for i in self.ignore)
        self._id_lut_cache: dict[tuple[int, int], np.ndarray] = {}
        self._rgb_lut_cache: dict[int, tuple] = {}

    # ---- look-ups -------------------------------------------------------------------------------
    def by_name(self, name: str) -> LabelClass:
        for c in self.classes:
            if c.name == name:
                return c
        raise SafelandError(f"label map '{self.name}' has no class '{name}'; its classes are "
                            f"{', '.join(c.name for c in self.classes)}")

    @property
    def has_colors(self) -> bool:
        return any(c.color is not None for c in self.classes)

    def value_of(self, cls: LabelClass, levels: int) -> int:
        """Target value of `cls` on the 5-rank (levels=5) or 3-grade (levels=3) scale; 255 when ignored."""
        if cls.id in self.ignore:
            return 255
        return cls.rank if levels == 5 else cls.grade

    def id_lut(self, levels: int, size: int = 256) -> np.ndarray:
        """uint8 table (size,) id -> rank/grade, 255 for ignored ids, UNKNOWN (254) for undefined ids."""
        key = (levels, size)
        lut = self._id_lut_cache.get(key)
        if lut is None:
            lut = np.full(size, UNKNOWN, dtype=np.uint8)
            for c in self.classes:
                if c.id < size:
                    lut[c.id] = self.value_of(c, levels)
            for i in self.ignore:  # ignore may list ids that no class names (e.g. a 255 'void')
                if i < size:
                    lut[i] = 255
            lut.flags.writeable = False
            self._id_lut_cache[key] = lut
        return lut

    def rgb_tables(self, levels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Tables for colour masks: per-channel uint8 (256,) value -> index, and the combined table.

        Each channel value is mapped to its index among the distinct values that channel takes in the
        palette (unknown values -> a sentinel index); the three indices address a small uint8 table
        (rank/grade, 255 ignored, 254 unknown). The tables stay cache-sized, so a colour mask costs three
        8-bit look-ups, two uint16 additions and one gather.

        Returns:
            (lut_r, lut_g, lut_b, table): uint16 (256,) tables already multiplied by their stride, and the
            uint8 table of size (Kr+1)*(Kg+1)*(Kb+1) < 65536 indexed by lut_r[r] + lut_g[g] + lut_b[b].
        """
        cached = self._rgb_lut_cache.get(levels)
        if cached is None:
            if not self.has_colors:
                raise SafelandError(f"label map '{self.name}' defines no colours, so it cannot read RGB masks; "
                                    "pass single-channel id masks or a label map with a colour per class")
            colored = [c for c in self.classes if c.color is not None]
            luts, sizes = [], []
            for ch in range(3):
                values = sorted({c.color[ch] for c in colored})
                lut = np.full(256, len(values), dtype=np.uint8)  # sentinel index = len(values)
                lut[values] = np.arange(len(values), dtype=np.uint8)
                luts.append(lut)
                sizes.append(len(values) + 1)
            if sizes[0] * sizes[1] * sizes[2] >= 65536:
                raise SafelandError(f"label map '{self.name}' has too many distinct colour values for the "
                                    "colour look-up (more than 39 per channel)")
            table = np.full(sizes[0] * sizes[1] * sizes[2], UNKNOWN, dtype=np.uint8)
            for c in colored:
                ir, ig, ib = (int(luts[ch][c.color[ch]]) for ch in range(3))
                table[(ir * sizes[1] + ig) * sizes[2] + ib] = self.value_of(c, levels)
            # Pre-multiplied uint16 per-channel tables: idx = T_r[r] + T_g[g] + T_b[b] (cv2.LUT keeps the
            # table's depth, so all three look-ups and the sums run in OpenCV).
            strides = (sizes[1] * sizes[2], sizes[2], 1)
            luts = [lut.astype(np.uint16) * np.uint16(st) for lut, st in zip(luts, strides)]
            for arr in (*luts, table):
                arr.flags.writeable = False
            cached = (luts[0], luts[1], luts[2], table)
            self._rgb_lut_cache[levels] = cached
        return cached

    def to_dict(self) -> dict:
        """JSON-ready description (the user-file format)."""
        return {
            "name": self.name, "description": self.description, "source": self.source,
            "classes": [{"name": c.name, "id": c.id, "color": list(c.color) if c.color else None,
                         "rank": c.rank, "grade": c.grade} for c in self.classes],
            "ignore": sorted(self.ignore),
        }


# ---- parsing and validation --------------------------------------------------------------------------

def _int(value, what: str, where: str, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) and not (
            isinstance(value, float) and value.is_integer()):
        raise SafelandError(f"{where}: {what} must be an integer, got {value!r}")
    v = int(value)
    if v < lo or (hi is not None and v > hi):
        rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise SafelandError(f"{where}: {what} must be in {rng}, got {v}")
    return v


def parse_label_map(data: dict, where: str, base: LabelMap | None = None) -> LabelMap:
    """Build and validate a LabelMap from its dict form; `where` names the file for error messages."""
    if not isinstance(data, dict):
        raise SafelandError(f"{where}: a label map must be a mapping with 'name', 'classes' and 'ignore'")
    known = {"name", "classes", "ignore", "description", "source", "extends", "aliases"}
    extra = set(data) - known
    if extra:
        raise SafelandError(f"{where}: unknown label-map field(s) {sorted(extra)}; allowed fields are {sorted(known)}")
    name = data.get("name", Path(where).stem)
    if not isinstance(name, str) or not name:
        raise SafelandError(f"{where}: 'name' must be a non-empty string")
    raw_classes = data.get("classes")
    if raw_classes is None and base is not None:
        classes = list(base.classes)
    else:
        if not isinstance(raw_classes, list) or not raw_classes:
            raise SafelandError(f"{where}: 'classes' must be a non-empty list of "
                                "{\"name\", \"id\", \"rank\"[, \"color\", \"grade\"]} entries")
        classes = []
        for k, c in enumerate(raw_classes):
            cw = f"{where}: classes[{k}]"
            if not isinstance(c, dict):
                raise SafelandError(f"{cw} must be a mapping with 'name', 'id' and 'rank'")
            bad = set(c) - {"name", "id", "color", "rank", "grade"}
            if bad:
                raise SafelandError(f"{cw} has unknown field(s) {sorted(bad)}; use name, id, color, rank, grade")
            for req in ("name", "id", "rank"):
                if req not in c:
                    raise SafelandError(f"{cw} lacks '{req}'; each class needs name, id and rank (0..4)")
            cname = c["name"]
            if not isinstance(cname, str) or not cname:
                raise SafelandError(f"{cw}: 'name' must be a non-empty string")
            cid = _int(c["id"], "'id'", cw, 0)
            rank = _int(c["rank"], "'rank'", cw, 0, 4)
            grade = RANK_TO_GRADE[rank] if c.get("grade") is None else _int(c["grade"], "'grade'", cw, 0, 2)
            color = c.get("color")
            if color is not None:
                if not isinstance(color, (list, tuple)) or len(color) != 3:
                    raise SafelandError(f"{cw}: 'color' must be [r, g, b] with 0..255 integers, got {color!r}")
                color = tuple(_int(v, "'color' values", cw, 0, 255) for v in color)
            classes.append(LabelClass(cname, cid, color, rank, grade))
    ids = [c.id for c in classes]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise SafelandError(f"{where}: class id(s) {dup} are used by more than one class; ids must be unique")
    names = [c.name for c in classes]
    dupn = sorted({n for n in names if names.count(n) > 1})
    if dupn:
        raise SafelandError(f"{where}: class name(s) {dupn} appear more than once; names must be unique")
    colors = [c.color for c in classes if c.color is not None]
    dupc = sorted({col for col in colors if colors.count(col) > 1})
    if dupc:
        raise SafelandError(f"{where}: colour(s) {[list(c) for c in dupc]} are used by more than one class; "
                            "a colour mask could not tell them apart")
    raw_ignore = data.get("ignore", [] if base is None else sorted(base.ignore))
    if not isinstance(raw_ignore, list):
        raise SafelandError(f"{where}: 'ignore' must be a list of class ids or class names")
    by_name = {c.name: c.id for c in classes}
    ignore = set()
    for v in raw_ignore:
        if isinstance(v, str):
            if v not in by_name:
                raise SafelandError(f"{where}: 'ignore' names '{v}', which is not a class; classes are "
                                    f"{', '.join(names)}")
            ignore.add(by_name[v])
        else:
            ignore.add(_int(v, "'ignore' ids", where, 0))
    desc = data.get("description", base.description if base else "")
    src = data.get("source", base.source if base else "")
    return LabelMap(name=name, classes=classes, ignore=frozenset(ignore), description=str(desc), source=str(src))


def _read_mapping(path: Path) -> dict:
    suffix = path.suffix.lower()
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SafelandError(f"{path}: cannot read the label map ({exc.strerror}); check the path") from None
    except UnicodeDecodeError:
        raise SafelandError(f"{path}: a label map must be UTF-8 text; is this the right file?") from None
    try:
        if suffix == ".json":
            return json.loads(text)
        if suffix in (".yaml", ".yml"):
            import yaml
            return yaml.safe_load(text)
        if suffix == ".toml":
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10: the same parser ships as 'tomli'
                try:
                    import tomli as tomllib  # type: ignore[no-redef]
                except ModuleNotFoundError:
                    raise SafelandError(f"{path}: TOML label maps need Python 3.11+ or the 'tomli' package; "
                                        "pip install tomli, or write the map as JSON") from None
            return tomllib.loads(text)
    except SafelandError:
        raise
    except Exception as exc:  # noqa: BLE001 - every parser has its own error type
        mark = getattr(exc, "problem_mark", None)  # YAML: say where, not the whole multi-line report
        why = f"line {mark.line + 1}: {exc.problem}" if mark is not None and getattr(exc, "problem", None) else exc
        raise SafelandError(f"{path}: not valid {suffix[1:].upper()} ({one_line(why)}); fix the syntax") from None
    raise SafelandError(f"{path}: label maps must be .json, .yaml/.yml or .toml files")


def load_label_map_file(path: str | os.PathLike, _extended_by: tuple[Path, ...] = ()) -> LabelMap:
    """Read and validate a user label map (JSON, YAML or TOML); its `extends` may name a built-in map or
    another map file (relative to the current folder)."""
    p = Path(path)
    if not p.is_file():
        raise SafelandError(f"label_map {p}: no such file; give a built-in name ({', '.join(sorted(LABEL_MAPS))}) "
                            "or the path of a JSON/YAML/TOML map")
    if p.resolve() in _extended_by:
        raise SafelandError(f"{_extended_by[0]}: its 'extends' chain comes back to {p}; remove the loop")
    data = _read_mapping(p)
    base = None
    if isinstance(data, dict) and data.get("extends"):
        name = str(data["extends"])
        try:
            if name in LABEL_MAPS:
                base = get_label_map(name)
            else:
                base = load_label_map_file(name, _extended_by + (p.resolve(),))
        except SafelandError as exc:
            if _extended_by:
                raise
            raise SafelandError(f"{p}: 'extends: {name}' cannot be used ({exc})") from None
    return parse_label_map(data, str(p), base=base)


@functools.lru_cache(maxsize=None)
def _load_builtin(filename: str) -> LabelMap:
    path = MAPS_DIR / filename
    data = json.loads(path.read_text(encoding="utf-8"))
    base = _load_builtin(f"{data['extends']}.json") if data.get("extends") else None
    return parse_label_map(data, str(path), base=base)


def _builtin_loaders() -> dict[str, Callable[[], LabelMap]]:
    loaders: dict[str, Callable[[], LabelMap]] = {}
    for path in sorted(MAPS_DIR.glob("*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        loader = functools.partial(_load_builtin, path.name)
        loaders[path.stem] = loader
        for alias in data.get("aliases", []):
            loaders[alias] = loader
    return loaders


# name -> zero-argument loader returning the LabelMap (cached); aliases point at the same loader.
LABEL_MAPS: dict[str, Callable[[], LabelMap]] = _builtin_loaders()


def get_label_map(name_or_path: "str | os.PathLike | LabelMap") -> LabelMap:
    """A built-in map by name (see LABEL_MAPS), a user map file, or a LabelMap passed through.

    Raises:
        SafelandError: unknown name (the message lists the valid names) or an invalid file.
    """
    if isinstance(name_or_path, LabelMap):
        return name_or_path
    key = str(name_or_path)
    if key in LABEL_MAPS:
        return LABEL_MAPS[key]()
    p = Path(key)
    if p.suffix.lower() in (".json", ".yaml", ".yml", ".toml") or p.exists():
        return load_label_map_file(p)
    raise SafelandError(f"unknown label map '{key}'; use one of {', '.join(sorted(LABEL_MAPS))} "
                        "or the path of a JSON/YAML/TOML map file")
