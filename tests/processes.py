"""Running a safeland command in a forked process and signalling it part-way: what the kill tests share."""

from __future__ import annotations

import os
import sys
import time


def signal_at(args, sig: int, delay_s: float) -> tuple[bool, int]:
    """Run `safeland ARGS` in a forked process (safeland already imported: no start-up to wait for) and send it
    `sig` after `delay_s`; returns (whether the signal was sent before it ended, its exit status)."""
    pid = os.fork()
    if pid == 0:  # the child: run the command, leave without pytest's clean-up
        code = 99
        try:
            from safeland.cli import main

            sys.stdout = sys.stderr = open(os.devnull, "w")
            code = main([str(a) for a in args])
        finally:
            os._exit(code)
    deadline = time.time() + delay_s
    while time.time() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return False, os.waitstatus_to_exitcode(status)
        time.sleep(0.002)
    os.kill(pid, sig)
    _, status = os.waitpid(pid, 0)
    return True, os.waitstatus_to_exitcode(status)
