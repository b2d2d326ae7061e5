import pytest

from safeland import SafelandError
from safeland.registry import create_from


def _needs_positive(x=1):
    if x <= 0:
        raise ValueError("x must be positive")
    return x


class _Buggy:
    def __init__(self, width: int = 3):
        self.width = width
        raise TypeError("a bug inside the constructor")


def _lazy(**kw):  # a factory that imports its class late and passes the keywords on, as trackers' do
    return _Buggy.__new__(_Buggy) if kw.pop("ok", False) else _needs_positive(**kw)


TABLE = {"b": dict, "a": _needs_positive, "buggy": _Buggy, "lazy": _lazy}


def test_create_from_builds_and_explains_errors():
    assert create_from(TABLE, "a", "thing", x=3) == 3
    assert create_from(TABLE, "b", "thing", k=1) == {"k": 1}  # no signature to check: the call decides
    with pytest.raises(SafelandError, match=r"unknown thing 'c'; choose one of: a, b, buggy, lazy"):
        create_from(TABLE, "c", "thing")
    with pytest.raises(SafelandError, match=r"thing 'a' does not accept these arguments .*y.*; it takes: x"):
        create_from(TABLE, "a", "thing", y=1)
    with pytest.raises(SafelandError, match=r"it takes: width"):
        create_from(TABLE, "buggy", "thing", height=1)


def test_errors_inside_the_constructor_come_through_unchanged():
    with pytest.raises(ValueError, match="^x must be positive$"):
        create_from(TABLE, "a", "thing", x=0)
    with pytest.raises(ValueError, match="^x must be positive$"):
        create_from(TABLE, "lazy", "thing", x=0)
    with pytest.raises(TypeError, match="^a bug inside the constructor$"):
        create_from(TABLE, "buggy", "thing", width=2)


def test_a_factory_passing_keywords_on_still_names_a_wrong_keyword():
    assert create_from(TABLE, "lazy", "thing", x=2) == 2
    with pytest.raises(SafelandError, match="thing 'lazy' does not accept these arguments"):
        create_from(TABLE, "lazy", "thing", y=2)


def test_registered_models_check_their_keywords():
    from safeland.models import create_model

    with pytest.raises(SafelandError, match="does not accept these arguments.*it takes:"):
        create_model("slz-regression", no_such_option=1)
