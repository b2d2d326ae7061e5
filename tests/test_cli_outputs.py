"""Every command that writes a named file refuses to replace an existing one unless --overwrite."""

import pytest

from safeland.cli import main

# command line with {out} for the output file; the inputs do not exist, so with --overwrite the command
# gets past the output check and stops at its first input instead
COMMANDS = {
    "evaluate": "evaluate --model default --dataset folder --root {tmp}/nodata --json {out}",
    "evaluate-landing": "evaluate-landing --model default --dataset folder --root {tmp}/nodata --json {out}",
    "track": "track --dets {tmp}/none.txt --out {out}",
    "track-eval": "track-eval --gt {tmp}/gt.txt --res {tmp}/res.txt --json {out}",
    "forecast-eval": "forecast-eval --dataset eth_ucy --root {tmp}/nodata --scene eth --model cv --json {out}",
    "forecast-ensemble": "forecast-ensemble {tmp}/a.pt {tmp}/b.pt --out {out}",
    "egomotion": "egomotion {tmp}/a.png {tmp}/b.png --json {out}",
    "export": "export --model {tmp}/none.pt --onnx {out}",
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_existing_output_file_is_kept_unless_overwrite(name, tmp_path, capsys):
    out = tmp_path / ("result.onnx" if name == "export" else "result.json")
    out.write_text("mine")
    argv = COMMANDS[name].format(tmp=tmp_path, out=out).split()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--overwrite" in err and str(out) in err
    assert out.read_text() == "mine"
    assert main(argv + ["--overwrite"]) == 2  # now it fails on the missing input, not on the output
    assert "--overwrite" not in capsys.readouterr().err
    assert out.read_text() == "mine"
