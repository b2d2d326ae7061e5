"""Rules of the package's shape (docs/ARCHITECTURE.md), checked on the source."""

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "safeland"


def _library_modules():
    return [p for p in PACKAGE.rglob("*.py") if "cli" not in p.relative_to(PACKAGE).parts[:1]]


def _imported(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_no_library_module_imports_the_cli():
    upward = {str(p.relative_to(PACKAGE)): m for p in _library_modules() if p.name != "__main__.py"
              for m in _imported(ast.parse(p.read_text())) if m == "safeland.cli" or m.startswith("safeland.cli.")}
    assert not upward, f"library modules import the CLI: {upward}"


# Modules that other engineers are rewriting in parallel (issue 16 is split); their messages move to
# parameter names when they land. Remove a name from here once its module is done.
FLAG_MESSAGES_PENDING = {"dynamic/forecast/data.py", "io.py", "training/settings.py"}
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def _error_strings(tree):
    """String pieces of every SafelandError(...) / missing_extra(...) call (f-string parts included)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and (getattr(node.func, "id", None) or getattr(node.func, "attr", None)) \
                in ("SafelandError", "missing_extra"):
            for n in ast.walk(node):
                if isinstance(n, ast.Constant) and isinstance(n.value, str):
                    yield n.lineno, n.value


def test_library_errors_name_parameters_not_flags():
    """The library speaks to Python callers; `safeland.cli.in_flags` turns parameter names into options."""
    found = []
    for p in _library_modules():
        rel = p.relative_to(PACKAGE).as_posix()
        if rel in FLAG_MESSAGES_PENDING:
            continue
        found += [f"{rel}:{line}: {FLAG.findall(text)}" for line, text in _error_strings(ast.parse(p.read_text()))
                  if FLAG.search(text)]
    assert not found, "library error messages name command-line flags:\n" + "\n".join(found)


def test_the_scan_sees_flags(tmp_path):
    """The check above would fail: it finds a flag in an f-string message."""
    tree = ast.parse('raise SafelandError(f"--top-k must be positive, got {k}")')
    assert [FLAG.findall(t) for _, t in _error_strings(tree)] == [["--top-k"]]


def test_cli_reports_parameters_as_its_options():
    from safeland.cli import in_flags

    options = {"top_k": "--top-k", "root": "--root", "format": "--format", "model": "--model"}
    assert in_flags("top_k must be a positive integer, got 0", options) == "--top-k must be a positive integer, got 0"
    assert in_flags("root /data/top_k/x: no such folder", options) == "--root /data/top_k/x: no such folder"
    assert in_flags("fmt 'tif' is not a depth format", options) == "--format 'tif' is not a depth format"
    assert in_flags("the model output is NaN; give top_k", options) == "the model output is NaN; give --top-k"
    assert in_flags("min_rank is unknown here", options) == "min_rank is unknown here"  # not this command's
    assert in_flags("cfg.yaml: missing out; pass `model`", options) == "cfg.yaml: missing out; pass --model"
    # a quoted name is a config key, not the parameter of the same name
    assert in_flags("c.yaml: missing 'top_k'; pass `top_k`", options) == "c.yaml: missing 'top_k'; pass --top-k"


def _commands():
    from safeland.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices


LONG_COMMANDS = {"map", "cues", "labels", "sim", "track", "dynamic", "evaluate-landing", "evaluate", "train",
                 "forecast-train"}  # the ones that loop over many inputs or epochs and show a progress bar


def test_long_commands_take_no_progress_and_every_bar_obeys_it():
    commands = _commands()
    missing = sorted(n for n in LONG_COMMANDS if "--no-progress" not in commands[n]._option_string_actions)
    assert not missing, f"long commands without --no-progress: {missing}"
    # every progress bar the CLI draws itself can be switched off
    for p in (PACKAGE / "cli").glob("*.py"):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "tqdm":
                assert any(k.arg == "disable" for k in node.keywords), f"{p.name}:{node.lineno}: tqdm without disable"


def test_output_options_are_called_out_and_old_spellings_still_parse():
    commands = _commands()
    visible = {n: [o for a in c._actions if a.help != "==SUPPRESS==" for o in a.option_strings]
               for n, c in commands.items()}
    assert not [n for n, opts in visible.items() if "--out-dir" in opts]
    train = commands["train"]
    assert train.parse_args(["c.yaml", "--out", "runs/a"]).out_dir == "runs/a"
    assert train.parse_args(["c.yaml", "--out-dir", "runs/b"]).out_dir == "runs/b"  # hidden alias
    fe = commands["forecast-eval"]
    base = ["--dataset", "mot", "--root", "r"]
    assert fe.parse_args(base + ["--gsd-m", "0.5"]).gsd_m == fe.parse_args(base + ["--m-per-px", "0.5"]).gsd_m == 0.5


def test_one_class_per_name_across_the_package():
    """Two classes of one name (there were two `Predictor`s: the image one and the forecasting protocol) make
    every import ambiguous to a reader; the forecasting interface is `Forecaster`."""
    seen: dict[str, list[str]] = {}
    for p in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                seen.setdefault(node.name, []).append(p.relative_to(PACKAGE).as_posix())
    assert seen["Predictor"] == ["static/predictor.py"] and seen["Forecaster"] == ["dynamic/forecast/predictors.py"]


# The layers of the package, lowest first (docs/ARCHITECTURE.md). A module imports only modules of its own layer
# and the layers below; within `dynamic/` and `static/` the stages of each chain import only earlier stages.
LAYERS = [
    ["errors"], ["types"], ["io", "registry", "metrics", "viz", "ground", "machine"],   # the base
    ["labels", "sim"], ["models"],                                   # labels and scenes; networks and checkpoints
    ["static"], ["landing"], ["dynamic"],                            # photo -> map -> sites; video -> agents
    ["training"], ["demo"], ["cli", "__main__"],
]
CHAINS = {"dynamic": ["egomotion", "detect", "track", "forecast", "corridors", "video"],
          "static": ["cues", "merge", "predictor", "mapping", "cluster"]}


def _module_name(path: Path, package: Path) -> str:
    parts = list(path.relative_to(package.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(package: Path = PACKAGE) -> dict[str, dict[str, int]]:
    """{module: {imported safeland module: line}} for every import in the source, in functions too; `from P
    import name` counts as an import of the submodule P.name where there is one, else of P."""
    modules = {_module_name(p, package): p for p in package.rglob("*.py")}

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        package_name = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = {}
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package_name.split(".")[:len(package_name.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            else:
                continue
            for target in targets:
                target = known(target) if target.startswith("safeland") else None
                if target and target != name:
                    edges.setdefault(target, node.lineno)
        graph[name] = edges
    return graph


def import_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The groups of modules that import each other in a loop (strongly connected components of size > 1)."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while not group or group[-1] != v:
                group.append(stack.pop())
                on_stack.discard(group[-1])
            if len(group) > 1:
                cycles.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def _layer(module: str) -> int | None:
    top = module.split(".")[1] if module.count(".") else None
    return next((i for i, names in enumerate(LAYERS) if top in names), None)


def _stage(module: str) -> tuple[str, int] | None:
    parts = module.split(".")
    if len(parts) > 2 and parts[1] in CHAINS and parts[2] in CHAINS[parts[1]]:
        return parts[1], CHAINS[parts[1]].index(parts[2])
    return None


def import_violations(graph: dict[str, dict[str, int]]) -> list[str]:
    """Imports that point up: to a higher layer, to a later stage of the same chain, or to the package facade."""
    found = []
    for module, edges in graph.items():
        if module == "safeland":  # the public API imports everything, lazily
            continue
        for target, line in edges.items():
            where = f"{module}:{line} imports {target}"
            if target == "safeland" and _layer(module) != len(LAYERS) - 1:
                found.append(f"{where} (the public facade; import the module itself)")
            elif target == "safeland":
                continue  # the CLI may read the facade's __version__
            elif _layer(module) is None or _layer(target) is None:
                found.append(f"{where} (a top-level name not in LAYERS)")
            elif _layer(target) > _layer(module):
                found.append(f"{where} (a higher layer)")
            elif _stage(module) and _stage(target) and _stage(module)[0] == _stage(target)[0] \
                    and _stage(target)[1] > _stage(module)[1]:
                found.append(f"{where} (a later stage of its chain)")
    return found


def test_no_import_cycles():
    cycles = import_cycles(import_graph())
    assert not cycles, "modules that import each other in a loop:\n" + "\n".join(map(str, cycles))


def test_every_import_points_down():
    found = import_violations(import_graph())
    assert not found, "imports that point up:\n" + "\n".join(found)


def test_the_import_checks_see_cycles_and_upward_imports(tmp_path):
    """The two checks above would fail: a loop, an import of a later chain stage and of a higher layer."""
    pkg = tmp_path / "safeland"
    for rel, text in {"__init__.py": "", "errors.py": "import safeland.landing.spec\n",
                      "landing/__init__.py": "", "landing/spec.py": "from safeland.errors import X\n",
                      "dynamic/__init__.py": "", "dynamic/track.py": "from safeland.dynamic import video\n",
                      "dynamic/video.py": "from safeland.dynamic.track import T\n"}.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text)
    graph = import_graph(pkg)
    assert sorted(map(tuple, import_cycles(graph))) == [("safeland.dynamic.track", "safeland.dynamic.video"),
                                                         ("safeland.errors", "safeland.landing.spec")]
    found = "\n".join(import_violations(graph))
    assert "safeland.errors:1 imports safeland.landing.spec (a higher layer)" in found
    assert "safeland.dynamic.track:1 imports safeland.dynamic.video (a later stage of its chain)" in found


MAX_MODULE_LINES, MAX_FUNCTION_LINES = 600, 120


def test_no_module_or_function_is_too_long_to_read():
    found = []
    for p in PACKAGE.rglob("*.py"):
        text = p.read_text()
        if text.count("\n") > MAX_MODULE_LINES:
            found.append(f"{p.relative_to(PACKAGE)}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                    node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES:
                found.append(f"{p.relative_to(PACKAGE)}:{node.lineno} {node.name}: "
                             f"{node.end_lineno - node.lineno + 1} lines")
    assert not found, f"over {MAX_MODULE_LINES} lines a module or {MAX_FUNCTION_LINES} a function:\n" + "\n".join(found)


def test_one_mot_reader():
    """MOT files are read in one place (`dynamic/track/mot.py`); the forecaster's trajectories build on it."""
    readers = [f"{p.relative_to(PACKAGE)}" for p in PACKAGE.rglob("*.py")
               for node in ast.walk(ast.parse(p.read_text())) if isinstance(node, ast.FunctionDef)
               and node.name == "read_mot"]
    assert readers == ["dynamic/track/mot.py"], readers


def test_the_public_api_resolves_without_importing_torch_up_front():
    """Every name of `safeland.__all__` is there, and `import safeland` alone loads no heavy library."""
    import subprocess
    import sys

    code = ("import sys, safeland; heavy = [m for m in ('torch', 'trackers', 'onnxruntime') if m in sys.modules]; "
            "assert not heavy, heavy; [getattr(safeland, n) for n in safeland.__all__]; "
            "from safeland import Predictor, Detector, VideoSafety, LandingSpec, select_sites, Camera, read_image; "
            "assert Predictor.__module__ == 'safeland.static.predictor' and VideoSafety.__module__ == "
            "'safeland.dynamic.video.pipeline'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_readme_imports_from_the_public_api():
    readme = (PACKAGE.parent / "README.md").read_text()
    names = set(re.findall(r"^from safeland import (.+)$", readme, re.M)[0].split(", ")) | \
        set(re.findall(r"^from safeland import (.+)$", readme, re.M)[1].split(", "))
    import safeland

    assert names <= set(safeland.__all__), names - set(safeland.__all__)
