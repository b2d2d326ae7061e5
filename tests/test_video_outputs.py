"""`safeland video` holds to the output rules of `map`, `track` and `detect` (issue 32): outputs never escape
--out through a link, a failed run leaves no new file and an earlier run untouched, SIGINT/SIGTERM finish whole
outputs and exit 130/143, a truncated file or a lost stream is said so (exit 3), and bad sizes, frame rates and
output folders get their own one-line messages. Small synthetic inputs (64x48 frames) so that each test takes
about a second; docs/reliability.md, "Video outputs (issue 32)"."""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from safeland.cli import main as cli
from safeland.dynamic.detect import Detector
from safeland.dynamic.video import VideoSafety
from safeland.io import TEMP_PREFIX
from test_detect import BlobRunner

OUTPUTS = ("video.mp4", "frames.jsonl", "tracks.txt", "summary.json", "report.md", "report.png")
COMMON = ["--gsd-m", "0.05", "--model", "none", "--forecaster", "current", "--footprint-m", "0.5", "--no-progress"]
W, H = 64, 48


def synthetic_frames(n: int, seed: int = 0, w: int = W, h: int = H) -> list[np.ndarray]:
    """A dark textured ground moving 1 px a frame under the camera and a bright 8x8 agent walking 2 px a frame
    (the stand-in detector finds bright blobs)."""
    rng = np.random.default_rng(seed)
    tex = cv2.resize((rng.random((24, 32, 3)) * 100).astype(np.uint8), (w + n + 8, h + 8),
                     interpolation=cv2.INTER_CUBIC)
    out = []
    for k in range(n):
        f = tex[4:4 + h, k:k + w].copy()
        x = 6 + 2 * k % (w - 14)
        f[18:26, x:x + 8] = 255
        out.append(f)
    return out


def write_video(path: Path, frames, fps: float = 5.0, fourcc: str = "mp4v") -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (frames[0].shape[1], frames[0].shape[0]))
    assert w.isOpened()
    for f in frames:
        w.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    w.release()
    return path


def write_folder(folder: Path, frames, ext: str = ".png") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, f in enumerate(frames):
        Image.fromarray(f).save(folder / f"{k + 1:06d}{ext}")
    return folder


@pytest.fixture(autouse=True)
def blob_detector(monkeypatch):
    """The stand-in detector network instead of the shipped one (loading it takes longer than the run)."""
    monkeypatch.setattr(Detector, "load", classmethod(lambda cls, *a, **k: Detector(BlobRunner(), input_px=640)))


def snapshot(folder: Path) -> dict:
    """Every entry of `folder`: a file's bytes, a link's target."""
    if not folder.exists():
        return {}
    return {p.name: ("link", os.readlink(p)) if p.is_symlink() else p.read_bytes() for p in sorted(folder.iterdir())}


def temp_files(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(TEMP_PREFIX)] if folder.is_dir() else []


def mp4_frames(path: Path) -> int:
    """Frames decoded from an MP4 (0 if it cannot be opened)."""
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.isOpened():
        ok, _ = cap.read()
        if not ok:
            break
        n += 1
    cap.release()
    return n


def check_run(out: Path) -> dict:
    """The outputs of one run, whole and consistent: every file present, regular, decodable, the same number of
    frames in frames.jsonl, video.mp4 and summary.json; returns summary.json."""
    for name in OUTPUTS:
        assert (out / name).is_file() and not (out / name).is_symlink() or name == "summary.json", name
    lines = (out / "frames.jsonl").read_text().splitlines()
    records = [json.loads(x) for x in lines]
    assert [r["frame"] for r in records] == list(range(len(records)))
    assert mp4_frames(out / "video.mp4") == len(records)
    for line in (out / "tracks.txt").read_text().splitlines():
        assert len(line.split(",")) == 10
    assert f"{len(records)} frames" in (out / "report.md").read_text()
    Image.open(out / "report.png").load()
    assert (out / "summary.json").is_file(), "summary.json"  # last: the file issue 32 adds
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames_read"] == len(records)
    return summary


def run_forked(args, at_frame: int | None = None, sig: int | None = None, log: Path | None = None) -> int:
    """`safeland ARGS` in a forked process that sends itself `sig` while it works on frame `at_frame`; returns its
    exit status (negative: killed by that signal)."""
    pid = os.fork()
    if pid == 0:  # the child: leave without pytest's clean-up
        code = 99
        try:
            if sig is not None:
                original = VideoSafety.update

                def update(self, rgb, *a, **k):
                    if self.index == at_frame:
                        os.kill(os.getpid(), sig)
                    return original(self, rgb, *a, **k)

                VideoSafety.update = update
            sys.stdout = sys.stderr = open(log or os.devnull, "w")
            code = cli([str(a) for a in args])
        finally:
            sys.stderr.flush()
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


# ------------------------------------------------------------------------------------------------ 1. links
def test_outputs_never_go_through_a_link_in_out(tmp_path):
    video = write_video(tmp_path / "v.mp4", synthetic_frames(4))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    victim = elsewhere / "victim.mp4"
    victim.write_bytes(b"someone else's file")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(elsewhere / "new.jsonl", out / "frames.jsonl")  # a dangling link: the file would be created there
    args = ["video", video, "--out", out, *COMMON]
    assert cli([str(a) for a in args]) == 2  # an entry of that name is there: refused without --overwrite
    assert not (elsewhere / "new.jsonl").exists() and (out / "frames.jsonl").is_symlink()
    os.symlink(victim, out / "video.mp4")
    assert cli([str(a) for a in args]) == 2
    assert cli([str(a) for a in [*args, "--overwrite"]]) == 0  # the links are replaced, not written through
    assert victim.read_bytes() == b"someone else's file" and not (elsewhere / "new.jsonl").exists()
    assert check_run(out)["frames_read"] == 4
    assert temp_files(out) == []


# ---------------------------------------------------------------------------------------- 2. failed runs
def test_a_frame_of_another_size_fails_before_any_output(tmp_path, capsys):
    frames = synthetic_frames(5)
    folder = write_folder(tmp_path / "frames", [f if k < 3 else f[:40] for k, f in enumerate(frames)])
    out = tmp_path / "out"
    assert cli(["video", str(folder), "--fps", "5", "--out", str(out), *COMMON]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "000004.png" in err and "64x40" in err and "64x48" in err, err
    assert snapshot(out) == {}


@pytest.mark.parametrize("defect", ["corrupt_jpeg_body", "chain_error", "unreadable_png"])
def test_a_run_that_fails_part_way_keeps_the_earlier_run(tmp_path, monkeypatch, capsys, defect):
    frames = synthetic_frames(6)
    good = write_folder(tmp_path / "good", frames, ".jpg")
    out = tmp_path / "out"
    assert cli(["video", str(good), "--fps", "5", "--out", str(out), *COMMON]) == 0
    earlier = snapshot(out)
    bad = write_folder(tmp_path / "bad", frames, ".jpg")
    if defect == "corrupt_jpeg_body":  # the header reads, the body does not: found while the run works
        data = (bad / "000004.jpg").read_bytes()
        (bad / "000004.jpg").write_bytes(data[: len(data) // 2])
    elif defect == "unreadable_png":
        (bad / "000004.jpg").unlink()
        (bad / "000004.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    else:
        original = VideoSafety.update

        def update(self, rgb, *a, **k):
            if self.index == 3:
                from safeland.errors import SafelandError

                raise SafelandError("frame 3: something went wrong (simulated)")
            return original(self, rgb, *a, **k)

        monkeypatch.setattr(VideoSafety, "update", update)
    capsys.readouterr()
    assert cli(["video", str(bad), "--fps", "5", "--out", str(out), "--overwrite", *COMMON]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert snapshot(out) == earlier  # untouched, and no new or temporary file
    fresh = tmp_path / "fresh"
    assert cli(["video", str(bad), "--fps", "5", "--out", str(fresh), *COMMON]) == 2
    assert snapshot(fresh) == {}


# --------------------------------------------------------------------------------------------- 3. signals
@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork and POSIX signals")
@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_finishes_whole_outputs_and_exits_non_zero(tmp_path, sig, code):
    video = write_video(tmp_path / "v.mp4", synthetic_frames(8))
    out = tmp_path / "out"
    assert run_forked(["video", video, "--out", out, *COMMON], at_frame=3, sig=sig) == code
    s = check_run(out)  # the MP4 opens, and every file covers the same frames
    assert s["status"] == "interrupted" and s["frames_promised"] == 8 and 3 <= s["frames_read"] < 8
    assert s["signal"] == signal.Signals(sig).name
    assert "interrupted" in (out / "report.md").read_text()
    assert temp_files(out) == []


def test_ctrl_c_on_a_file_exits_130(tmp_path, monkeypatch, capsys):
    video = write_video(tmp_path / "v.mp4", synthetic_frames(6))
    original = VideoSafety.update

    def update(self, rgb, *a, **k):  # Ctrl-C during the fourth frame (self.index: the last frame done)
        if self.index == 2:
            raise KeyboardInterrupt
        return original(self, rgb, *a, **k)

    monkeypatch.setattr(VideoSafety, "update", update)
    out = tmp_path / "out"
    assert cli(["video", str(video), "--out", str(out), *COMMON]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert check_run(out)["frames_read"] == 3


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork and POSIX signals")
def test_ctrl_c_stops_a_live_stream_on_purpose_with_exit_0(tmp_path):
    video = write_video(tmp_path / "v.mp4", synthetic_frames(8))
    out = tmp_path / "out"
    url = f"file://{video}"  # a URL: a stream, which runs until the user stops it
    assert run_forked(["video", url, "--out", out, *COMMON], at_frame=3, sig=signal.SIGINT) == 0
    s = check_run(out)
    assert s["status"] == "stopped" and s["input_kind"] == "stream"
    assert run_forked(["video", url, "--out", out, "--overwrite", *COMMON], at_frame=3, sig=signal.SIGTERM) == 143
    assert check_run(out)["status"] == "interrupted"


# ------------------------------------------------------------------------------------ 4. incomplete inputs
def test_a_truncated_file_is_reported_and_exits_3(tmp_path, capsys):
    full = write_video(tmp_path / "full.avi", synthetic_frames(10), fourcc="MJPG")
    data = full.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.55)])
    out = tmp_path / "out"
    assert cli(["video", str(cut), "--out", str(out), *COMMON]) == 3
    err = capsys.readouterr().err
    assert "cut.avi" in err and "truncated" in err
    s = check_run(out)
    assert s["status"] == "truncated" and s["frames_promised"] == 10 and 0 < s["frames_read"] < 10
    report = (out / "report.md").read_text()
    assert "truncated" in report and f"{s['frames_read']} of the 10 frames" in report
    assert cli(["video", str(full), "--out", str(tmp_path / "o2"), *COMMON]) == 0
    s = check_run(tmp_path / "o2")
    assert s["status"] == "complete" and s["frames_promised"] == s["frames_read"] == 10


class _StallingCapture:
    """A live stream that sends 4 frames, then nothing (every read waits, then fails)."""

    real = cv2.VideoCapture

    def __new__(cls, source, *a):
        if not str(source).startswith("rtsp://"):
            return cls.real(source, *a)
        return super().__new__(cls)

    def __init__(self, source, *a):
        self.sent = 0

    def isOpened(self):
        return True

    def read(self):
        if self.sent >= 4:
            time.sleep(0.3)
            return False, None
        self.sent += 1
        return True, cv2.cvtColor(synthetic_frames(4)[self.sent - 1], cv2.COLOR_RGB2BGR)

    def get(self, prop):
        return 5.0 if prop == cv2.CAP_PROP_FPS else -1.0

    def release(self):
        pass


def test_a_stalled_stream_is_reported_and_exits_3(tmp_path, monkeypatch, capsys):
    from safeland.dynamic.video import sources

    monkeypatch.setattr(cv2, "VideoCapture", _StallingCapture)
    monkeypatch.setattr(sources, "STALL_S", 0.2, raising=False)  # a read that waits this long before failing: a stall
    out = tmp_path / "out"
    assert cli(["video", "rtsp://drone/live", "--out", str(out), *COMMON]) == 3
    assert "stalled" in capsys.readouterr().err
    s = check_run(out)
    assert s["status"] == "stalled" and s["frames_promised"] is None and s["frames_read"] == 4
    assert "stalled" in (out / "report.md").read_text()


def test_help_documents_the_exit_statuses(capsys):
    assert cli(["video", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split()).lower()
    assert "exit status" in text and "3" in text and "130" in text and "143" in text


# ------------------------------------------------------------------------------------------- 5. messages
@pytest.mark.parametrize("size,expect", [((1, 1), "at least 32x32"), ((9000, 5000), "8191")])
def test_a_frame_size_the_chain_or_encoder_cannot_take_gets_its_own_message(tmp_path, capsys, size, expect):
    folder = tmp_path / "frames"
    folder.mkdir()
    for k in range(2):
        Image.new("1", size).save(folder / f"{k + 1:06d}.png")
    out = tmp_path / "out"
    assert cli(["video", str(folder), "--fps", "5", "--out", str(out), *COMMON]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err and f"{size[0]}x{size[1]}" in err, err
    assert "encoder" not in err or "8191" in err
    assert not out.exists()


def _read_only_folder(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o555)
        return d
    for d in (Path("/sys/fs"), Path("/proc/sys")):  # root writes anywhere a mode allows: a read-only mount
        try:
            Path(d / "probe").touch()
        except OSError:
            return d
    pytest.skip("no read-only folder here")


def test_a_read_only_out_gets_its_own_message(tmp_path, capsys):
    video = write_video(tmp_path / "v.mp4", synthetic_frames(3))
    ro = _read_only_folder(tmp_path)
    assert cli(["video", str(video), "--out", str(ro), *COMMON]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(ro) in err and "encoder" not in err and "write" in err, err


def test_an_absurd_frame_rate_gets_its_own_message(tmp_path, capsys):
    folder = write_folder(tmp_path / "frames", synthetic_frames(3))
    for fps in ("1e-9", "0", "5000"):
        assert cli(["video", str(folder), "--fps", fps, "--out", str(tmp_path / "out"), *COMMON]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--fps" in err and "encoder" not in err, err
    assert not (tmp_path / "out").exists()


def test_the_library_names_its_parameters(tmp_path):
    from safeland.dynamic.video.outputs import check_video_size_and_fps
    from safeland.errors import SafelandError

    with pytest.raises(SafelandError, match="^fps must be"):
        check_video_size_and_fps(64, 48, 1e-9)
    with pytest.raises(SafelandError, match="at least 32x32"):
        check_video_size_and_fps(1, 1, 5.0)
    check_video_size_and_fps(64, 48, 5.0)


# -------------------------------------------------------------------------------------------- fuzzing
FUZZ = {"inputs": 0, "exit_0": 0, "exit_2": 0, "exit_3": 0, "failures": 0}
FUZZ_EXAMPLES = int(os.environ.get("SAFELAND_FUZZ_EXAMPLES", "8"))  # per container


def _corrupt(data: bytes, rng) -> bytes:
    """Truncated, overwritten, inserted or zeroed bytes somewhere in a file."""
    kind = rng.integers(4)
    at = int(rng.integers(len(data)))
    if kind == 0:
        return data[:at]
    if kind == 1:
        n = int(rng.integers(1, 64))
        return data[:at] + rng.integers(0, 256, n, dtype=np.uint8).tobytes() + data[at + n:]
    if kind == 2:
        return data[:at] + rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes() + data[at:]
    n = int(rng.integers(16, 4096))
    return data[:at] + bytes(min(n, len(data) - at)) + data[at + n:]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork (a decoder crash must not end the test run)")
@pytest.mark.parametrize("container,fourcc", [("avi", "MJPG"), ("mp4", "mp4v")])
def test_corrupt_video_files_give_whole_outputs_or_one_line_and_nothing(tmp_path, container, fourcc):
    rng = np.random.default_rng(32 + len(container))
    data = write_video(tmp_path / f"good.{container}", synthetic_frames(8), fourcc=fourcc).read_bytes()
    for i in range(FUZZ_EXAMPLES):
        bad = tmp_path / f"bad{i}.{container}"
        bad.write_bytes(_corrupt(data, rng))
        out, log = tmp_path / f"out{i}", tmp_path / f"log{i}.txt"
        t0 = time.time()
        code = run_forked(["video", bad, "--out", out, *COMMON], log=log)
        FUZZ["inputs"] += 1
        FUZZ[f"exit_{code}"] = FUZZ.get(f"exit_{code}", 0) + 1
        said = [x for x in log.read_text(errors="replace").splitlines() if x.startswith("safeland video:")]
        try:
            assert code in (0, 2, 3) and time.time() - t0 < 60, (code, log.read_text(errors="replace")[-2000:])
            if code == 2:  # refused: one line naming INPUT, nothing written
                assert len(said) == 1 and bad.name in said[0] and snapshot(out) == {}, said
            else:
                s = check_run(out)
                assert s["status"] == ("complete" if code == 0 else "truncated") and temp_files(out) == []
                assert code == 0 or (len(said) == 1 and "truncated" in said[0]), said
        except AssertionError:
            FUZZ["failures"] += 1
            raise


def test_report_video_fuzz(capsys):
    with capsys.disabled():
        print(f"\nvideo fuzz: {FUZZ}")
