"""The one exception type meant for people.

Raise `SafelandError` with a single sentence that names the file or argument at fault and what to do
about it. The CLI prints that sentence and exits with status 2; anything else is a bug and shows a
traceback only with `--debug`.
"""


class SafelandError(Exception):
    """A user-facing error: bad input, missing file, missing optional dependency."""


def missing_extra(package: str, extra: str) -> SafelandError:
    """Error for an optional dependency that is not installed."""
    return SafelandError(
        f"this feature needs the optional package '{package}': install it with "
        f"pip install \"safeland[{extra}]\""
    )


def one_line(message: object, limit: int = 160) -> str:
    """A library's error message squeezed onto one line (YAML and others span several), cut at `limit`."""
    text = " ".join(str(message).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."
