"""Parameter parsing shared by the mapfbench commands: click context, solver specs, counts."""

from __future__ import annotations

import click

from mapfbench.errors import MapfbenchError
from mapfbench.solvers import SolverSpec

__all__ = ["CONTEXT", "parse_solvers", "positive"]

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
