"""What this process may use of the machine: its CPUs, and thread counts capped at them.

Asking for more threads than there are CPUs never runs faster, and absurd counts crash native libraries (100000
threads ended `detect` and `video` with a segmentation fault in OpenBLAS and made `map` hang), so every thread
count the library hands to torch or onnxruntime goes through `cap_threads`.
"""

from __future__ import annotations

import os
import warnings

from safeland.errors import SafelandError


def available_cpus() -> int:
    """The CPUs this process may run on: its affinity mask where the OS has one (a container's or `taskset`'s
    limit), else `os.cpu_count()`."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def cap_threads(threads, name: str = "threads") -> int:
    """A thread count of at least 1, capped at `available_cpus()` with a warning that says so."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise SafelandError(f"{name} must be a whole number of threads >= 1, got {threads!r}")
    cpus = available_cpus()
    if threads > cpus:
        warnings.warn(f"{name} {threads}: this process may use {cpus} CPU(s); using {cpus}", stacklevel=2)
        return cpus
    return threads
