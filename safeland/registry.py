"""Registries are plain dicts of name -> constructor; `create_from` builds one entry with errors for people."""

from __future__ import annotations

from typing import Any, Callable, Mapping

from safeland.errors import SafelandError


def create_from(table: Mapping[str, Callable[..., Any]], name: str, what: str, **kwargs: Any) -> Any:
    """Call `table[name](**kwargs)`.

    Args:
        table: the registry.
        name: the entry to build.
        what: how to name the registry in messages, e.g. "model" or "tracker (--tracker)".

    Raises:
        SafelandError: an unknown name (listing the valid ones), or arguments the constructor rejects.
    """
    if name not in table:
        raise SafelandError(f"unknown {what} {name!r}; choose one of: {', '.join(sorted(table))}")
    try:
        return table[name](**kwargs)
    except TypeError as exc:
        raise SafelandError(f"{what} {name!r} does not accept these arguments ({exc}); check the argument names") from None
    except ValueError as exc:
        raise SafelandError(f"bad value for {what} {name!r}: {exc}") from None
