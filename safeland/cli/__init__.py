"""The `safeland` command: one thin subcommand per library capability.

Each module named in SUBCOMMAND_MODULES defines `register(subparsers)`, which adds its parsers and sets
`func=handler` on each. A handler takes the parsed args and returns an exit status (0 = success).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from safeland import __version__
from safeland.errors import SafelandError

# Order = order in `safeland --help`. Add a module here when you add a subcommand file.
SUBCOMMAND_MODULES = [
    "safeland.cli.demo",
    "safeland.cli.labels",
    "safeland.cli.cues",
    "safeland.cli.sim",
    "safeland.cli.forecast",
    "safeland.cli.detect",
    "safeland.cli.track",
    "safeland.cli.dynamic",
    "safeland.cli.video",
    "safeland.cli.egomotion",
    "safeland.cli.landing",
    "safeland.cli.model",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="safeland",
        description="Graded safety maps and ranked landing sites for UAVs from aerial images and video.",
    )
    parser.add_argument("--version", action="version", version=f"safeland {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SafelandError as exc:
        if args.debug:
            raise
        print(f"safeland {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"safeland {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
