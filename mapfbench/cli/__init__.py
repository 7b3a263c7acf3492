"""The mapfbench command line: run, solvers, report, compare, paired, render, generate, validate,
export, check-plan."""

from __future__ import annotations

import click

from mapfbench import __version__
from mapfbench.cli.exchange_commands import check_plan, export
from mapfbench.cli.params import CONTEXT
from mapfbench.cli.result_commands import compare, paired, render, report
from mapfbench.cli.suite_commands import generate, run, solvers, validate

__all__ = ["main"]


@click.group(context_settings=CONTEXT)
@click.version_option(__version__, "-V", "--version", prog_name="mapfbench")
def main() -> None:
    """Benchmark multi-agent path finding solvers (CBS/ECBS, HCA*, re-planning, ORCA, G2RL).

    \b
    Quick start:
      mapfbench run --scenario scenarios/smoke.toml --out results/smoke
      mapfbench report results/smoke
    """


for _command in (
    run,
    solvers,
    report,
    compare,
    paired,
    render,
    generate,
    validate,
    export,
    check_plan,
):
    main.add_command(_command)
