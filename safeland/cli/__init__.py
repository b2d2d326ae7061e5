"""The `safeland` command: one thin subcommand per library capability.

Each module named in SUBCOMMAND_MODULES defines `register(subparsers)`, which adds its parsers and sets
`func=handler` on each. A handler takes the parsed args and returns an exit status (0 = success).

The top of the package: it may import anything, and nothing imports it.
"""

from __future__ import annotations

import argparse
import importlib
import re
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


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line (the message and where to read more), like every other error of the
    command; its subparsers inherit the class."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="safeland",
        description="Graded safety maps and ranked landing sites for UAVs from aerial images and video.",
    )
    parser.add_argument("--version", action="version", version=f"safeland {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for command in sub.choices.values():  # what `in_flags` needs to speak to the user in this command's options
        options: dict[str, str] = {}
        for action in command._actions:
            long = [o for o in action.option_strings if o.startswith("--")]
            if long and action.help != argparse.SUPPRESS:  # hidden aliases are not what we tell people
                options.setdefault(action.dest, long[0])
        command.set_defaults(_options=options)
    return parser


def add_no_progress_argument(parser: argparse.ArgumentParser) -> None:
    """`--no-progress`, the same on every command that shows a progress bar (bars go to stderr)."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


# Library parameters whose command-line option has another name.
PARAMETER_DESTS = {"fmt": "format", "hfov_deg": "fov_deg", "dfi": "depth", "size_px": "size", "n_frames": "frames",
                   "pred_len": "pred", "endpoint": "mavlink",
                   "slice_px": "slice", "iou_threshold": "iou", "address": "cluster"}


def in_flags(message: str, options: dict[str, str]) -> str:
    """A library message, which names Python parameters (`top_k`), in the command's options (`--top-k`).

    `options` maps the command's argparse dests to their option strings. A parameter-like name (with an
    underscore, or one of `PARAMETER_DESTS`) is replaced wherever it stands as a whole word outside a path; a
    plain word (`root`, `split`) only where it opens the message, as in "root /data: no such folder", or where
    it is written in backticks ("pass `out`"), so ordinary words stay words. A name in single quotes is a
    config key or a value ("missing 'out_dir'"), not a parameter, and stays as written.
    """
    names = {d: d for d in options}
    names.update({p: d for p, d in PARAMETER_DESTS.items() if d in options})
    for name in sorted(names, key=len, reverse=True):
        flag = options[names[name]]
        message = message.replace(f"`{name}`", flag)
        if "_" in name or name in PARAMETER_DESTS:
            message = re.sub(rf"(?<![\w./'-]){re.escape(name)}(?![\w/'-]|\.\w)", flag, message)
        elif re.match(rf"{re.escape(name)}\b(?![=(./])", message):
            message = flag + message[len(name):]
    return message


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a refused argument (2, one line already printed), --help or --version (0)
        return int(exc.code or 0)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SafelandError as exc:
        if args.debug:
            raise
        print(f"safeland {args.command}: error: {in_flags(str(exc), getattr(args, '_options', {}))}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"safeland {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
