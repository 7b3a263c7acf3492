"""Parameter types shared by the mapfbench commands: solver specs, counts, seconds, paths."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import click

from mapfbench.errors import MapfbenchError
from mapfbench.solvers import SolverSpec

__all__ = [
    "CONTEXT",
    "FileStem",
    "NewDirectory",
    "NewFile",
    "Seconds",
    "make_directory",
    "parse_solvers",
    "positive",
]

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


def parse_solvers(
    ctx: click.Context, param: click.Parameter, values: tuple[str, ...]
) -> list[SolverSpec]:
    from mapfbench.solvers import parse_spec

    specs: list[SolverSpec] = []
    for v in values:
        try:
            spec = parse_spec(v)
        except MapfbenchError as exc:
            raise click.BadParameter(str(exc), ctx=ctx, param=param) from None
        if spec in specs:
            # the same label twice would be two runs of one (scenario, instance, solver) key
            raise click.BadParameter(f"{spec.label} is given twice", ctx=ctx, param=param)
        specs.append(spec)
    return specs


def positive(ctx: click.Context, param: click.Parameter, value: int | None) -> int | None:
    if value is not None and value < 1:
        raise click.BadParameter(f"must be at least 1, got {value}", ctx=ctx, param=param)
    return value


class Seconds(click.ParamType):
    """A duration in seconds: a finite number above 0 (NaN or inf would disable a limit)."""

    name = "seconds"

    def convert(self, value: object, param: click.Parameter | None, ctx: click.Context | None):
        try:
            x = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number of seconds", param, ctx)
        if not math.isfinite(x) or x <= 0:
            self.fail(f"must be a finite number of seconds above 0, got {value}", param, ctx)
        return x


def _writable_base(path: Path) -> str | None:
    """Why ``path`` cannot be made as a directory, or None: its first existing ancestor must
    be a directory we may write in."""
    base = path.absolute()
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        return f"{base} is not a directory"
    if not os.access(base, os.W_OK | os.X_OK):
        return f"cannot write in {base}"
    return None


def make_directory(path: Path) -> None:
    """Create ``path`` and its parents, or fail with one line naming it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise click.ClickException(f"{path}: cannot create the directory ({why})") from None


class NewFile(click.Path):
    """A file to write; missing parent directories are created when it is written."""

    def __init__(self) -> None:
        super().__init__(dir_okay=False, path_type=Path)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        path = Path(os.fsdecode(super().convert(value, param, ctx)))
        why = _writable_base(path.parent)
        if why:
            self.fail(f"{path}: {why}", param, ctx)
        return path


class NewDirectory(click.Path):
    """A directory to write into: existing, or creatable under a writable directory."""

    def __init__(self) -> None:
        super().__init__(file_okay=False, path_type=Path)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        path = Path(os.fsdecode(super().convert(value, param, ctx)))
        why = _writable_base(path)
        if why:
            self.fail(f"{path}: {why}", param, ctx)
        return path


class FileStem(click.ParamType):
    """A file name without directories, so that nothing is written outside its folder."""

    name = "stem"

    def convert(self, value: object, param: click.Parameter | None, ctx: click.Context | None):
        text = str(value)
        if not text or text in (".", "..") or "/" in text or "\\" in text or "\0" in text:
            self.fail(f"{text!r} is not a plain file name (no directories)", param, ctx)
        return text
