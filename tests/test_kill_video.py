"""SIGKILL, SIGTERM and SIGINT `safeland video --overwrite` at random moments over an earlier complete run (issue
32). After a SIGKILL the folder holds the earlier run, byte for byte (plus temporary files), or, when the run had
finished, a complete new one; after a SIGTERM / SIGINT the run exits 143 / 130 with a complete set of the frames
done (summary.json says "interrupted") or the earlier run untouched, and no temporary file. Then the next run
finishes with every output valid and no temporary file left. KILLS records the figures (docs/reliability.md,
"Video outputs (issue 32)")."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from processes import signal_at
from test_video_outputs import COMMON, check_run, snapshot, synthetic_frames, temp_files, write_video

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork and POSIX signals")

# per signal: rounds, signals that landed (a draw after the run's end lets it finish), what the folder held after
# (the earlier run kept, a partial run published, a finished run), temporary files the kills left
KILLS = {name: {"rounds": 0, "landed": 0, "earlier_kept": 0, "partial_published": 0, "finished": 0,
                "temp_files_cleaned": 0} for name in ("SIGKILL", "SIGTERM", "SIGINT")}
ROUNDS = int(os.environ.get("SAFELAND_KILL_ROUNDS", "4"))  # per signal
FRAMES = 30


def _new_run(out, earlier: dict) -> bool:
    """Whether `out` holds a whole run other than `earlier`: every output valid and consistent, and every file
    that changes from run to run (timings) changed, so that no file of the earlier run is mixed in."""
    check_run(out)
    now = snapshot(out)
    return all(now[n] != earlier[n] for n in ("frames.jsonl", "summary.json", "report.md"))


def _kept(out, earlier: dict) -> bool:
    return {k: v for k, v in snapshot(out).items() if not k.startswith(".safeland-tmp-")} == earlier


def _setup(tmp_path):
    """A 30-frame video, an earlier complete run in `out`, and the duration of a run in a forked process."""
    from test_detect import BlobRunner

    from safeland.dynamic.detect import Detector

    Detector.load = classmethod(lambda cls, *a, **k: Detector(BlobRunner(), input_px=640))  # forked children too
    video = write_video(tmp_path / "v.mp4", synthetic_frames(FRAMES))
    out = tmp_path / "out"
    args = ["video", video, "--out", out, *COMMON, "--overwrite"]
    from safeland.cli import main

    assert main([str(a) for a in [*args[:3], tmp_path / "warm", *args[4:]]]) == 0  # imports done: forks start at once
    durations = []
    for _ in range(2):  # the shorter of two undisturbed runs in a forked process, as the signalled ones
        t0 = time.time()
        assert signal_at(args, signal.SIGKILL, 600) == (False, 0)
        durations.append(time.time() - t0)
    return args, out, min(durations)


@pytest.fixture
def restore_detector_load():
    from safeland.dynamic.detect import Detector

    original = Detector.__dict__["load"]
    yield
    Detector.load = original


def test_video_survives_sigkill_at_random_moments(tmp_path, restore_detector_load):
    rng = np.random.default_rng(32)
    args, out, full_s = _setup(tmp_path)
    k = KILLS["SIGKILL"]
    for _ in range(ROUNDS):
        earlier = snapshot(out)
        landed, code = signal_at(args, signal.SIGKILL, rng.uniform(0, full_s))
        k["rounds"] += 1
        k["landed"] += landed
        k["temp_files_cleaned"] += len(temp_files(out))
        if _kept(out, earlier):
            k["earlier_kept"] += 1
        else:  # the run had published its set: a whole new run, none of the earlier one mixed in
            assert _new_run(out, earlier) and (code == 0 or landed)
            k["finished"] += 1
        assert signal_at(args, signal.SIGKILL, 600) == (False, 0)  # the next run finishes
        assert check_run(out)["status"] == "complete" and temp_files(out) == []


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_video_sigterm_and_sigint_at_random_moments_finish_whole_outputs(tmp_path, restore_detector_load, sig,
                                                                        code):
    rng = np.random.default_rng(int(sig))
    args, out, full_s = _setup(tmp_path)
    k = KILLS[sig.name]
    for _ in range(ROUNDS):
        earlier = snapshot(out)
        landed, got = signal_at(args, sig, rng.uniform(0, full_s))
        k["rounds"] += 1
        k["landed"] += landed
        assert temp_files(out) == []  # the run itself removed its temporary files
        if got == 0:  # it had finished
            assert _new_run(out, earlier) and check_run(out)["status"] == "complete"
            k["finished"] += 1
        elif _kept(out, earlier):  # stopped before a frame was done, or before safeland started (-sig)
            assert got in (code, -sig), got
            k["earlier_kept"] += 1
        else:
            assert got == code and _new_run(out, earlier)
            s = json.loads((out / "summary.json").read_text())
            assert s["status"] == "interrupted" and s["exit_status"] == code and s["signal"] == sig.name
            assert 1 <= s["frames_read"] <= FRAMES and s["frames_promised"] == FRAMES
            k["partial_published"] += 1
        assert signal_at(args, signal.SIGKILL, 600) == (False, 0)
        assert check_run(out)["status"] == "complete" and temp_files(out) == []


def test_report_video_kills(capsys):
    with capsys.disabled():
        print(f"\nvideo kills survived: {KILLS}")
