"""Shared test fixtures.

Real-data tests read `../shared/data` beside the project (override with SAFELAND_DATA) and skip with a
message where it is absent, as in a user's fresh clone.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("SAFELAND_DATA", PROJECT_ROOT.parent / "shared" / "data"))


def _dataset_dir(name: str) -> Path:
    path = SHARED_DATA / name
    if not path.is_dir():
        pytest.skip(f"real data not found at {path} (set SAFELAND_DATA to the shared data folder)")
    return path


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Root of the shared real data; skips the test when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA} (set SAFELAND_DATA to the shared data folder)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def aeroscapes_root() -> Path:
    return _dataset_dir("aeroscapes")


@pytest.fixture(scope="session")
def semantic_drone_root() -> Path:
    return _dataset_dir("semantic_drone")


@pytest.fixture(scope="session")
def midair_root() -> Path:
    return _dataset_dir("midair")


@pytest.fixture(autouse=True)
def _limit_threads():
    """One torch thread: tests run beside other processes, where extra threads only wait for cores."""
    try:
        import torch
    except ImportError:  # pragma: no cover
        return
    torch.set_num_threads(1)


@pytest.fixture
def one_thread():
    """A single torch thread: tiny LSTMs run faster without thread hand-offs on a busy 2-core machine."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Cached ONNX exports go to a folder of the test session, never into the user's ~/.cache."""
    before = os.environ.get("SAFELAND_CACHE_DIR")
    os.environ["SAFELAND_CACHE_DIR"] = str(tmp_path_factory.mktemp("safeland_cache"))
    yield
    if before is None:
        os.environ.pop("SAFELAND_CACHE_DIR", None)
    else:
        os.environ["SAFELAND_CACHE_DIR"] = before
