"""Rules of the package's shape (docs/ARCHITECTURE.md), checked on the source."""

import ast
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
