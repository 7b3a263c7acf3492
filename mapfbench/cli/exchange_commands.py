"""The commands that speak the field's formats: export and check-plan."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from mapfbench.cli.params import CONTEXT
from mapfbench.errors import MapfbenchError

__all__ = ["check_plan", "export"]


class _MalformedInput(click.ClickException):
    """A malformed or unreadable input file: one line, exit status 2."""

    exit_code = 2


class BenchmarkFile(click.ParamType):
    """A map or scen file: a path, or a shipped benchmark file ``movingai:NAME``."""

    name = "file"

    def __init__(self, kind: str) -> None:
        self.kind = kind

    def convert(self, value: object, param: click.Parameter | None, ctx: click.Context | None):
        from mapfbench import movingai

        text = str(value)
        if movingai.is_benchmark_name(text):
            try:
                return movingai.resolve(text, self.kind)  # type: ignore[arg-type]
            except MapfbenchError as exc:
                self.fail(str(exc), param, ctx)
        path = Path(text)
        if not path.is_file():
            self.fail(f"{text}: no such {self.kind} file", param, ctx)
        return path


@click.command(context_settings=CONTEXT)
@click.argument("directory", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["tracker", "visualizer"]),
    required=True,
    help="tracker: one MAPF Tracker submission CSV; visualizer: one mapf-visualizer / "
    "LaCAM result file per run.",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(path_type=Path),
    help="The CSV file (tracker) or the folder of result files (visualizer).",
)
def export(directory: Path, fmt: str, out: Path) -> None:
    """Export the solved runs of a results directory in the field's formats.

    Only classic MAPF runs in which every agent reached its goal are exported (agents stay
    at goals, no dynamic obstacles); each agent's plan is its executed actions up to its
    last arrival, its cost the classic one, the lower bound the sum of the individual
    shortest-path lengths. Cells are written (x,y) with x the column and y the row.

    Exit status: 0 written, 1 nothing to export or unreadable results.

    \b
    Examples:
      mapfbench export results/quick --format tracker --out quick.csv
      mapfbench export results/quick --format visualizer --out quick-plans/
    """
    from mapfbench.interchange.export import export_results

    try:
        written, skipped = export_results(directory, fmt, out)
    except (OSError, ValueError, MapfbenchError) as exc:
        raise click.ClickException(str(exc)) from None
    note = f" ({skipped} runs left out: not solved classic MAPF)" if skipped else ""
    click.echo(f"{len(written)} file(s) written -> {out}{note}")


def _matching(plans: list[Any], map_file: Path, scen_file: Path, result: Path) -> list[Any]:
    """The plans of ``result`` for this map and scen (a Tracker CSV names its instances)."""
    key = (Path(map_file).stem, Path(scen_file).stem)
    named = [p for p in plans if p.instance is None or p.instance == key]
    if not named:
        raise _MalformedInput(f"{result}: no row for map {key[0]} and scen {key[1]}")
    return named


@click.command("check-plan", context_settings=CONTEXT)
@click.argument("map_file", metavar="MAP", type=BenchmarkFile("map"))
@click.argument("scen_file", metavar="SCEN", type=BenchmarkFile("scen"))
@click.argument("result", type=click.Path(dir_okay=False, exists=True, path_type=Path))
def check_plan(map_file: Path, scen_file: Path, result: Path) -> None:
    """Validate another solver's plan with the simulator's rules.

    RESULT is a mapf-visualizer / LaCAM result file or a MAPF Tracker submission CSV; a
    plan for n agents is checked against the first n rows of SCEN (MAP and SCEN may be
    movingai:NAME). The rules are the benchmark's: vertex and swap conflicts, static
    obstacles, agents stay at their goals. Prints "cost N (lower bound L)" or the first
    conflict, for example "RESULT: conflict at t=T between agents A and B (vertex) at
    (x,y)" (x = column, y = row); a Tracker CSV gets one line per row, named by its line.

    Exit status: 0 valid, 1 a conflict or another broken rule, 2 a malformed file.
    """
    from mapfbench.formats import check_scen_against_map, read_map, read_scen
    from mapfbench.interchange.check import check_plan as check
    from mapfbench.interchange.plans import read_plan_file

    try:
        grid = read_map(map_file)
        entries = read_scen(scen_file)
        plans = read_plan_file(result)
    except (OSError, ValueError, MapfbenchError) as exc:
        raise _MalformedInput(str(exc)) from None
    plans = _matching(plans, map_file, scen_file, result)
    broken = False
    for plan in plans:
        where = plan.source if len(plans) > 1 else str(result)
        if plan.agents > len(entries):
            raise _MalformedInput(
                f"{plan.source}: {plan.agents} agents but {scen_file} has {len(entries)} rows"
            )
        rows = entries[: plan.agents]
        try:
            check_scen_against_map(rows, grid, str(scen_file))
        except MapfbenchError as exc:
            raise _MalformedInput(str(exc)) from None
        starts = [e.start for e in rows]
        goals = [e.goal for e in rows]
        mismatch = [
            what
            for what, stated, want in (
                ("starts", plan.starts, starts),
                ("goals", plan.goals, goals),
            )
            if stated is not None and stated.tolist() != [list(c) for c in want]
        ]
        if mismatch:
            broken = True
            click.echo(
                f"{where}: its {mismatch[0]}= differ from the first {plan.agents} rows "
                f"of {scen_file}"
            )
            continue
        try:
            verdict = check(grid, starts, goals, plan, name=str(scen_file))  # type: ignore[arg-type]
        except ValueError as exc:
            raise _MalformedInput(str(exc)) from None
        if verdict.violation is not None:
            broken = True
            click.echo(f"{where}: {verdict.violation.describe()}")
        else:
            prefix = f"{where}: " if len(plans) > 1 else ""
            click.echo(f"{prefix}cost {verdict.cost} (lower bound {verdict.lower_bound})")
    if broken:
        raise SystemExit(1)
