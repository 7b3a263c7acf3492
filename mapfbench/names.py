"""Looking a name up in a registry, with the closest registered names when it is not there."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["unknown_name"]


def unknown_name(what: str, name: str, known: Iterable[str]) -> str:
    """The one-line message for a ``name`` that is not among ``known``.

    Examples
    --------
    >>> unknown_name("solver", "cbz", ["cbs", "ecbs"])
    "unknown solver 'cbz'; did you mean cbs, ecbs? (registered: cbs, ecbs)"
    >>> unknown_name("reward", "x", [])
    "unknown reward 'x' (registered: none)"
    """
    names = list(known)
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return f"unknown {what} {name!r}{hint} (registered: {', '.join(names) or 'none'})"
