import pytest

from safeland import SafelandError
from safeland.registry import create_from


def _needs_positive(x=1):
    if x <= 0:
        raise ValueError("x must be positive")
    return x


TABLE = {"b": dict, "a": _needs_positive}


def test_create_from_builds_and_explains_errors():
    assert create_from(TABLE, "a", "thing", x=3) == 3
    with pytest.raises(SafelandError, match=r"unknown thing 'c'; choose one of: a, b"):
        create_from(TABLE, "c", "thing")
    with pytest.raises(SafelandError, match="does not accept"):
        create_from(TABLE, "a", "thing", y=1)
    with pytest.raises(SafelandError, match="bad value for thing 'a': x must be positive"):
        create_from(TABLE, "a", "thing", x=0)
