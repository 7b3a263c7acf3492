"""The MovingAI MAPF benchmark shipped as package data, found by name (``movingai:NAME``)."""

from __future__ import annotations

import atexit
import contextlib
import difflib
from importlib import resources
from pathlib import Path
from typing import Literal

from mapfbench.errors import MapfbenchError

__all__ = [
    "PREFIX",
    "Kind",
    "MovingAINameError",
    "is_benchmark_name",
    "names",
    "resolve",
]

PREFIX = "movingai:"
"""How a suite file names a shipped benchmark file: ``movingai:random-32-32-20``."""

Kind = Literal["map", "scen"]
"""The two kinds of shipped file."""
_SUFFIX: dict[str, str] = {"map": ".map", "scen": ".scen"}
_FOLDER: dict[str, str] = {"map": "maps", "scen": "scen"}
_extracted = contextlib.ExitStack()  # files of a zipped install, extracted while we run
atexit.register(_extracted.close)


class MovingAINameError(MapfbenchError, LookupError):
    """A ``movingai:NAME`` that names no shipped file; the message lists close names."""


def is_benchmark_name(text: str) -> bool:
    """Whether ``text`` is a ``movingai:NAME`` reference rather than a path."""
    return text.startswith(PREFIX)


def _folder(kind: Kind) -> resources.abc.Traversable:
    return resources.files("mapfbench").joinpath("data", "movingai", _FOLDER[kind])


def names(kind: Kind) -> tuple[str, ...]:
    """The shipped names of ``kind`` (``"map"`` or ``"scen"``), sorted, without suffix."""
    suffix = _SUFFIX[kind]
    return tuple(
        sorted(
            entry.name[: -len(suffix)]
            for entry in _folder(kind).iterdir()
            if entry.name.endswith(suffix)
        )
    )


def resolve(reference: str, kind: Kind) -> Path:
    """The file of a shipped benchmark map or scen.

    Parameters
    ----------
    reference : str
        ``movingai:NAME`` or plain ``NAME``; a trailing ``.map`` / ``.scen`` is allowed
        (``movingai:random-32-32-20.map``).
    kind : {"map", "scen"}
        Which folder to look in.

    Returns
    -------
    Path
        A file on disk (extracted for the life of the process if the package is zipped).

    Raises
    ------
    MovingAINameError
        For a name that is not shipped, listing the close names.

    Examples
    --------
    >>> resolve("movingai:random-32-32-20", "map").name
    'random-32-32-20.map'
    """
    name = reference[len(PREFIX) :] if is_benchmark_name(reference) else reference
    suffix = _SUFFIX[kind]
    if name.endswith(suffix):
        name = name[: -len(suffix)]
    entry = _folder(kind).joinpath(name + suffix)
    if not name or "/" in name or "\\" in name or not entry.is_file():
        known = names(kind)
        close = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
        hint = (
            f"; did you mean {', '.join(close)}?"
            if close
            else f" ({len(known)} shipped, e.g. {', '.join(known[:3])})"
        )
        raise MovingAINameError(f"no MovingAI {kind} named {name!r}{hint}")
    if isinstance(entry, Path):
        return entry.absolute()
    return Path(_extracted.enter_context(resources.as_file(entry)))
