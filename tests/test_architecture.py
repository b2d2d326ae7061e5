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
FLAG_MESSAGES_PENDING = {"track.py", "egomotion.py", "forecast/data.py", "io.py", "train.py"}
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
