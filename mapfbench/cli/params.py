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
    "parse_solvers",
    "positive",
]

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


def parse_solvers(
    ctx: click.Context, param: click.Parameter, values: tuple[str, ...]
) -> list[SolverSpec]:
    from mapfbench.solvers import parse_spec

    specs = []
    for v in values:
        try:
            specs.append(parse_spec(v))
        except MapfbenchError as exc:
            raise click.BadParameter(str(exc), ctx=ctx, param=param) from None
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


class NewFile(click.Path):
    """A file to write, in a directory that exists."""

    def __init__(self) -> None:
        super().__init__(dir_okay=False, path_type=Path)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        path = Path(os.fsdecode(super().convert(value, param, ctx)))
        parent = path.parent
        if not parent.is_dir():
            self.fail(f"{path}: directory {parent} does not exist", param, ctx)
        return path


class NewDirectory(click.Path):
    """A directory to write into: existing, or creatable under a writable directory."""

    def __init__(self) -> None:
        super().__init__(file_okay=False, path_type=Path)

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None):
        path = Path(os.fsdecode(super().convert(value, param, ctx)))
        base = path.absolute()
        while not base.exists():
            base = base.parent
        if not base.is_dir():
            self.fail(f"{path}: {base} is not a directory", param, ctx)
        if not os.access(base, os.W_OK | os.X_OK):
            self.fail(f"{path}: cannot write in {base}", param, ctx)
        return path


class FileStem(click.ParamType):
    """A file name without directories, so that nothing is written outside its folder."""

    name = "stem"

    def convert(self, value: object, param: click.Parameter | None, ctx: click.Context | None):
        text = str(value)
        if not text or text in (".", "..") or "/" in text or "\\" in text or "\0" in text:
            self.fail(f"{text!r} is not a plain file name (no directories)", param, ctx)
        return text
