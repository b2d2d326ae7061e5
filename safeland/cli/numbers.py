"""Argument types that range-check numeric options as they are parsed.

Every numeric option of the CLI uses one of these instead of plain `int`/`float`, so that `--iou 5`,
`--max-images -1` or `--margin-px nan` are refused with one line naming the option, never run with a
silently wrong meaning. `float("nan")` passes every comparison-free check, hence the explicit finite test.
"""

from __future__ import annotations

import argparse
import math
import sys

from safeland.machine import available_cpus


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False, lo_open: bool = False,
           hi_open: bool = False, multiple_of: int | None = None, kind: str | None = None):
    """An argparse `type` accepting a finite number (an integer if `integer`) within [lo, hi] (open ends
    where `lo_open` / `hi_open`), a multiple of `multiple_of` if given; `kind` names it in the message
    (default "a number" / "an integer")."""
    kind = kind or ("an integer" if integer else "a number")
    if lo is not None and hi is not None:
        want = f"{kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    elif lo is not None:
        want = f"{kind} {'>' if lo_open else '>='} {lo:g}"
    elif hi is not None:
        want = f"{kind} {'<' if hi_open else '<='} {hi:g}"
    else:
        want = f"{kind}, finite"
    if multiple_of:
        want += f", a multiple of {multiple_of}"

    def parse(text: str):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}") from None
        ok = math.isfinite(value)
        ok = ok and (lo is None or (value > lo if lo_open else value >= lo))
        ok = ok and (hi is None or (value < hi if hi_open else value <= hi))
        ok = ok and (not multiple_of or value % multiple_of == 0)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        return value

    parse.__name__ = want  # argparse names the type in some messages
    return parse


FINITE = number()
POSITIVE = number(0, lo_open=True)
NON_NEGATIVE = number(0)
FRACTION = number(0, 1)
PROBABILITY = number(0, 1, lo_open=True, hi_open=True, kind="a probability")
FOV_DEG = number(0, 180, lo_open=True, hi_open=True)
PITCH_DEG = number(0, 90, hi_open=True)  # a camera's optical axis from nadir (safeland.types.Camera)
COUNT = number(1, integer=True)  # how many of something, at least one
NON_NEGATIVE_INT = number(0, integer=True)
SEED = number(0, 2 ** 32 - 1, integer=True)
RANK = number(0, 4, integer=True)


def threads(option: str = "--threads"):
    """An argparse `type` for a thread count: an integer >= 1, capped at `available_cpus()` with a one-line
    warning on stderr (asking for 100000 threads ended `detect` and `video` with a segmentation fault in
    OpenBLAS and made `map` hang); more threads than CPUs never runs faster."""
    count = number(1, integer=True)

    def parse(text: str) -> int:
        value = count(text)
        cpus = available_cpus()
        if value > cpus:
            print(f"safeland: warning: {option} {text}: this process may use {cpus} CPU(s); using {cpus}",
                  file=sys.stderr)
            return cpus
        return value

    parse.__name__ = "a thread count"
    return parse


THREADS = threads("--threads")  # every --threads option (inference threads)
WRITERS = threads("--writers")  # map --writers (encoding threads)
