"""`safeland demo` (the README's first command): runs end to end offline and never overwrites unasked."""

from safeland.cli import main
from safeland.demo import DEMO_FILES


def test_demo_writes_every_file_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "demo_out"
    assert main(["demo", "--out", str(out)]) == 0
    for name in DEMO_FILES:
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    # The numbers come from this run: the model's map, the landing decision, ego-motion, tracking, forecasting.
    for needle in ("mIoU", "Best site", "median corner error", "agents tracked", "ADE", "On the dynamic map"):
        assert needle in report, needle
    before = (out / "report.md").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["demo", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "report.md").stat().st_mtime_ns == before
