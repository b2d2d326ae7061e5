"""Registries are plain dicts of name -> constructor; `create_from` builds one entry with errors for people."""

from __future__ import annotations

import inspect
from typing import Any, Callable, Mapping

from safeland.errors import SafelandError


def create_from(table: Mapping[str, Callable[..., Any]], name: str, what: str, **kwargs: Any) -> Any:
    """Call `table[name](**kwargs)` after checking the keyword names against the constructor's signature.

    Args:
        table: the registry.
        name: the entry to build.
        what: how to name the registry in messages, e.g. "model".

    Raises:
        SafelandError: an unknown name (listing the valid ones), or keywords the constructor does not take
            (listing the ones it does). Errors raised inside the constructor come through unchanged: a bug in
            a model's `__init__` is not a wrong argument name.
    """
    if name not in table:
        raise SafelandError(f"unknown {what} {name!r}; choose one of: {', '.join(sorted(table))}")
    build = table[name]
    try:
        signature = inspect.signature(build)
    except (TypeError, ValueError):  # some builtins have no signature
        signature = None
    checkable = signature is not None and all(p.kind is not p.VAR_KEYWORD for p in signature.parameters.values())
    if checkable:
        try:
            signature.bind(**kwargs)
        except TypeError as exc:
            takes = [p.name for p in signature.parameters.values()
                     if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
            raise SafelandError(f"{what} {name!r} does not accept these arguments ({exc}); it takes: "
                                f"{', '.join(takes) or 'no keyword arguments'}") from None
        return build(**kwargs)
    try:
        return build(**kwargs)
    except TypeError as exc:
        # A factory taking **kwargs passes them on unchecked: Python's own complaint about a keyword name is
        # then the caller's mistake. Any other TypeError is the constructor's own and comes through.
        if "unexpected keyword argument" not in str(exc):
            raise
        raise SafelandError(f"{what} {name!r} does not accept these arguments ({exc}); check the argument "
                            "names") from None
