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
FLAG_MESSAGES_PENDING = {"forecast/data.py", "io.py", "train.py"}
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
    assert seen["Predictor"] == ["inference.py"] and seen["Forecaster"] == ["forecast/predictors.py"]


VIDEO_CHAIN = ["egomotion", "detect", "track", "forecast", "dynamic"]  # docs/ARCHITECTURE.md, in order


def test_video_chain_stages_import_only_earlier_stages():
    """The Ch. 5 packages are a chain (egomotion -> detect -> track -> forecast -> dynamic): no stage imports a
    later one, so the folder order is the data flow."""
    found = []
    for i, stage in enumerate(VIDEO_CHAIN):
        files = [PACKAGE / f"{stage}.py"] if (PACKAGE / f"{stage}.py").is_file() else (PACKAGE / stage).rglob("*.py")
        for p in files:
            for node in ast.walk(ast.parse(p.read_text())):
                names = [node.module or ""] if isinstance(node, ast.ImportFrom) else \
                    [a.name for a in node.names] if isinstance(node, ast.Import) else []
                for name in names:
                    parts = name.split(".")
                    if len(parts) > 1 and parts[0] == "safeland" and parts[1] in VIDEO_CHAIN[i + 1:]:
                        found.append(f"{p.relative_to(PACKAGE)}:{node.lineno} imports {name}")
    assert not found, "a video stage imports a later one:\n" + "\n".join(found)
