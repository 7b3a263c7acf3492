"""The commands that read suites and run solvers: run, solvers, generate, validate."""

from __future__ import annotations

import signal
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import click
import numpy as np

from mapfbench.cli.params import (
    CONTEXT,
    FileStem,
    NewDirectory,
    Seconds,
    make_directory,
    parse_solvers,
    positive,
)
from mapfbench.errors import FormatError, MapfbenchError
from mapfbench.solvers import SolverSpec

if TYPE_CHECKING:
    from mapfbench.runner import RunSummary

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_REFUSED",
    "EXIT_SOLVER_FAILED",
    "EXIT_TERMINATED",
    "generate",
    "run",
    "solvers",
    "validate",
]

EXIT_REFUSED = 1
"""``run`` refused its input before running anything (the suite, a solver that cannot be
made, an output directory or ``--resume`` that would mix results), or the backend failed
(the runs it finished are kept)."""
EXIT_SOLVER_FAILED = 3
"""``run`` finished, but some solver failed every one of its jobs with one same error."""
EXIT_INTERRUPTED = 130
"""``run`` was interrupted (SIGINT, Ctrl-C); the finished runs are kept."""
EXIT_TERMINATED = 143
"""``run`` got SIGTERM (``timeout``, SLURM, ``docker stop``); the finished runs are kept."""


class _Terminated(BaseException):
    """Raised in the main thread by SIGTERM, so that it unwinds like a KeyboardInterrupt."""


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the cleanup
    raise _Terminated


@contextmanager
def _sigterm_unwinds() -> Iterator[None]:
    """SIGTERM handled like SIGINT while the block runs: the stack unwinds (workers stopped,
    the results written) instead of the process dying at once."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _describe(summary: RunSummary) -> str:
    """One line: the runs per status, ``ok`` ones split into solved and unsolved."""
    counts = []
    for status, n in summary.statuses.items():
        if status == "ok" and summary.unsolved:
            counts.append(f"{n} ok ({summary.unsolved} unsolved)")
        else:
            counts.append(f"{n} {status}")
    return (
        f"{summary.ran} runs ({summary.skipped} skipped as done): "
        f"{', '.join(counts) or 'nothing to run'} -> {summary.out}"
    )


@click.command(context_settings=CONTEXT)
@click.option(
    "--scenario",
    "suite_path",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Suite file (TOML).",
)
@click.option(
    "--out",
    required=True,
    type=NewDirectory(),
    help="Results directory (runs.parquet, agents.parquet).",
)
@click.option(
    "--solver",
    "solvers",
    multiple=True,
    callback=parse_solvers,
    metavar="SPEC",
    help="Solver to run instead of the suite's list: NAME or NAME:key=value,...; repeatable.",
)
@click.option(
    "--jobs",
    "-j",
    default=None,
    callback=positive,
    type=int,
    help="Jobs at once: worker processes with --backend local [default: 1]; jobs in flight"
    " with --backend ray [default: the cluster's CPUs].",
)
@click.option(
    "--backend",
    type=click.Choice(["local", "ray"]),
    default="local",
    show_default=True,
    help="Where jobs run: worker processes here, or Ray tasks (the [ray] extra).",
)
@click.option(
    "--ray-address",
    default=None,
    metavar="ADDRESS",
    help="Ray cluster to join (ray://HOST:10001, HOST:6379 or auto) [default: start a local Ray].",
)
@click.option(
    "--limit",
    type=int,
    default=None,
    callback=positive,
    help="Run only the first N instances of each scenario.",
)
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Override the suite seed.")
@click.option(
    "--resume",
    is_flag=True,
    help="Skip runs already in --out; refused if its suite file, seed or solvers differ.",
)
@click.option(
    "--force",
    is_flag=True,
    help="With --resume: mix results of another suite file, seed or solvers anyway (the"
    " metadata records both).",
)
@click.option(
    "--time-limit",
    type=Seconds(),
    default=None,
    help="Seconds per job (instance x solver), overriding the suite's.",
)
@click.option(
    "--record-dynamic",
    is_flag=True,
    help="Also record dynamic obstacles' executed trajectories (dynamic.parquet).",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
def run(
    suite_path: Path,
    out: Path,
    solvers: list[SolverSpec],
    jobs: int | None,
    backend: str,
    ray_address: str | None,
    limit: int | None,
    seed: int | None,
    resume: bool,
    force: bool,
    time_limit: float | None,
    record_dynamic: bool,
    quiet: bool,
) -> None:
    """Run every (instance x solver) of a suite and write Parquet results.

    The suite is checked first (solvers made once, memory, placement): any problem is
    printed as FILE:LINE: MESSAGE and nothing runs. SIGTERM, like Ctrl-C, stops the
    workers and writes the finished runs.

    \b
    Exit codes:
      0    every job ran (the summary counts the runs per status)
      1    refused: the suite, a solver, --out or --resume (nothing ran); or the
           backend failed (the runs it finished are kept)
      2    bad command line (an unknown option, a malformed value)
      3    every job ran, but some solver failed all its jobs with one same error
      130  interrupted (SIGINT, Ctrl-C); finished runs kept, continue with --resume
      143  terminated (SIGTERM); finished runs kept, continue with --resume

    \b
    Examples:
      mapfbench run --scenario scenarios/smoke.toml --out results/smoke
      mapfbench run --scenario scenarios/paper/single.toml --out results/single -j 2 --limit 10
      mapfbench run --scenario suite.toml --out r --solver astar --solver global-replanning
      mapfbench run --scenario suite.toml --out r --resume
      mapfbench run --scenario scenarios/paper/multi.toml --out r --backend ray --ray-address auto
    """
    if ray_address is not None and backend != "ray":
        raise click.BadParameter("needs --backend ray", param_hint="--ray-address")
    if force and not resume:
        raise click.BadParameter("needs --resume", param_hint="--force")
    from tqdm import tqdm

    from mapfbench.runner import plan_jobs, run_suite
    from mapfbench.scenario import check_runnable, load_suite

    try:
        suite = load_suite(suite_path, seed=seed)
    except (MapfbenchError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    problems = check_runnable(suite, solvers or None, limit=limit)
    for problem in problems:
        click.echo(problem, err=True)
    if problems:
        sys.exit(EXIT_REFUSED)
    make_directory(out)
    total = len(plan_jobs(suite, solvers or None, limit=limit))
    bar = tqdm(total=total, unit="run", disable=quiet, file=sys.stderr, dynamic_ncols=True)

    def progress(done: int, failures: int, todo: int) -> None:
        if bar.total != todo:
            bar.reset(total=todo)
        bar.n = done
        bar.set_postfix(failures=failures, refresh=False)
        bar.refresh()

    try:
        with _sigterm_unwinds():
            summary = run_suite(
                suite,
                out,
                solvers=solvers or None,
                jobs=jobs,
                limit=limit,
                time_limit=time_limit,
                resume=resume,
                force=force,
                record_dynamic=record_dynamic,
                progress=progress,
                command=" ".join(sys.argv),
                backend=backend,
                ray_address=ray_address,
            )
    except (FileExistsError, MapfbenchError) as exc:
        bar.close()
        raise click.ClickException(str(exc)) from None
    except (KeyboardInterrupt, _Terminated) as exc:
        bar.close()
        what = "terminated" if isinstance(exc, _Terminated) else "interrupted"
        click.echo(f"{what}; finished runs are in {out} (continue with --resume)", err=True)
        sys.exit(EXIT_TERMINATED if isinstance(exc, _Terminated) else EXIT_INTERRUPTED)
    finally:
        bar.close()
    click.echo(_describe(summary))
    for failed in summary.failed_solvers:
        click.echo(
            f"error: {failed.solver} failed all its {failed.jobs} jobs: {failed.message}",
            err=True,
        )
    if summary.failed_solvers:
        sys.exit(EXIT_SOLVER_FAILED)


@click.command(context_settings=CONTEXT)
def solvers() -> None:
    """List registered solvers: kind, what a policy sees, description and parameters.

    \b
    Example:
      mapfbench solvers
    """
    from mapfbench.solvers import available

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        infos = available()
    for w in caught:
        click.echo(f"warning: {w.message}", err=True)
    if not infos:
        click.echo("no solvers registered")
        return
    header = ("solver", "kind", "sees", "description")
    rows = [
        (name, info.kind, info.observability if info.kind == "policy" else "all", info.description)
        for name, info in infos.items()
    ]
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(3)]
    for row in [header, *rows]:
        click.echo("  ".join([*(f"{v:<{w}}" for v, w in zip(row, widths, strict=False)), row[3]]))
        info = infos.get(row[0])
        if info is not None and row is not header:
            params = ", ".join(
                f"{p.name}: {p.type.__name__} = {p.default!r}" for p in info.parameters.values()
            )
            click.echo(" " * (widths[0] + 2) + f"parameters: {params or '(none)'}")


@click.command(context_settings=CONTEXT)
@click.option(
    "--family",
    type=click.Choice(["regular", "random", "free"]),
    required=True,
    help="Map generator.",
)
@click.option("--height", type=click.IntRange(min=1), default=40, show_default=True)
@click.option("--width", type=click.IntRange(min=1), default=40, show_default=True)
@click.option(
    "--static-density",
    type=click.FloatRange(0, 1, max_open=True),
    default=None,
    help="Static obstacle density [default: the paper's for the family].",
)
@click.option(
    "--agents",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Agents per instance (0: map only).",
)
@click.option("--instances", type=click.IntRange(min=1), default=1, show_default=True)
@click.option(
    "--manhattan",
    type=click.IntRange(min=1),
    default=None,
    help="Exact start-goal Manhattan distance.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option(
    "--name", type=FileStem(), default=None, help="File stem [default: FAMILY-HxW-sSEED]."
)
@click.option(
    "--out-dir",
    type=NewDirectory(),
    default=Path("."),
    show_default=True,
)
def generate(
    family: str,
    height: int,
    width: int,
    static_density: float | None,
    agents: int,
    instances: int,
    manhattan: int | None,
    seed: int,
    name: str | None,
    out_dir: Path,
) -> None:
    """Write a generated map as MovingAI .map and, with --agents, instances as .scen.

    Instance i of the .scen is rows [i*agents, (i+1)*agents), the layout that
    ``[scenario.agents] scen = ...`` of a suite reads (the bucket column groups rows by
    length, as MovingAI does).

    \b
    Examples:
      mapfbench generate --family random --height 100 --width 100 --out-dir maps
      mapfbench generate --family regular --agents 32 --instances 100 --seed 1 --out-dir maps
    """
    from mapfbench.footprint import FootprintError, check_fits, grid_bytes
    from mapfbench.formats import write_map, write_scen
    from mapfbench.generators import generate_map, place_agents
    from mapfbench.problem import stream_rng

    stem = name or f"{family}-{height}x{width}-s{seed}"
    try:
        check_fits(f"a {height} x {width} map", grid_bytes(height, width))
    except FootprintError as exc:
        raise click.ClickException(str(exc)) from None
    make_directory(out_dir)
    try:
        grid = generate_map(family, height, width, static_density, stream_rng(seed, "map"))
    except ValueError as exc:
        raise click.ClickException(str(exc)) from None
    map_path = out_dir / f"{stem}.map"
    write_map(grid, map_path)
    click.echo(f"wrote {map_path} ({grid.free_count} free cells)")
    if agents:
        starts, goals = [], []
        for i in range(instances):
            try:
                s, g = place_agents(
                    grid, agents, stream_rng(seed + i, "agents"), manhattan=manhattan
                )
            except ValueError as exc:
                raise click.ClickException(f"instance {i}: {exc}") from None
            starts.append(s)
            goals.append(g)
        scen_path = out_dir / f"{stem}.scen"
        write_scen(scen_path, map_path.name, grid, np.concatenate(starts), np.concatenate(goals))
        click.echo(f"wrote {scen_path} ({instances} instances x {agents} agents)")


@click.command(context_settings=CONTEXT)
@click.argument("suite_file", type=click.Path(dir_okay=False, path_type=Path))
def validate(suite_file: Path) -> None:
    """Check a suite file and the maps and scen files it names, without running anything.

    Once the schema holds, also checks that its jobs can start (solvers made, memory,
    placement; what ``run`` checks first). Prints every problem as FILE:LINE: MESSAGE and
    exits 1 if there is any.

    \b
    Example:
      mapfbench validate scenarios/paper/single.toml
    """
    from mapfbench.scenario import check_suite

    try:
        problems = check_suite(suite_file)  # the schema, then check_runnable's checks
    except (FormatError, OSError) as exc:
        problems = [str(exc)]
    for p in problems:
        click.echo(p, err=True)
    if problems:
        raise SystemExit(1)
    click.echo(f"{suite_file}: ok")
