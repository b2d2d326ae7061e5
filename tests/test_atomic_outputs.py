"""Outputs: permissions follow the umask, temporary files are recognisable and cleaned, sets appear whole."""

from __future__ import annotations

import os
import stat
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from safeland import io
from safeland.cli import main


@pytest.fixture
def umask():
    before = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(before)


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o027, 0o640), (0o002, 0o664)])
def test_outputs_follow_the_umask(tmp_path, umask, mask, mode):
    umask(mask)
    for path in (io.write_png(tmp_path / "a.png", np.zeros((4, 4), np.uint8)),
                 io.write_json(tmp_path / "a.json", {"x": 1}),
                 io.write_npz(tmp_path / "a.npz", x=np.zeros(3))):
        assert stat.S_IMODE(path.stat().st_mode) == mode, path
