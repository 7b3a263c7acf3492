"""The mapfbench command line: run, solvers, report, compare, paired, render, generate, validate."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import click
import numpy as np

from mapfbench import __version__
from mapfbench.errors import FormatError, MapfbenchError
from mapfbench.solvers import SolverSpec

__all__ = ["main"]

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


def _parse_solver(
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


def _positive(ctx: click.Context, param: click.Parameter, value: int | None) -> int | None:
    if value is not None and value < 1:
        raise click.BadParameter(f"must be at least 1, got {value}", ctx=ctx, param=param)
    return value


@click.group(context_settings=CONTEXT)
@click.version_option(__version__, "-V", "--version", prog_name="mapfbench")
def main() -> None:
    """Benchmark multi-agent path finding solvers (CBS/ECBS, HCA*, re-planning, ORCA, G2RL).

    \b
    Quick start:
      mapfbench run --scenario scenarios/smoke.toml --out results/smoke
      mapfbench report results/smoke
    """


@main.command(context_settings=CONTEXT)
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
    type=click.Path(file_okay=False, path_type=Path),
    help="Results directory (runs.parquet, agents.parquet).",
)
@click.option(
    "--solver",
    "solvers",
    multiple=True,
    callback=_parse_solver,
    metavar="SPEC",
    help="Solver to run instead of the suite's list: NAME or NAME:key=value,...; repeatable.",
)
@click.option(
    "--jobs",
    "-j",
    default=None,
    callback=_positive,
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
    callback=_positive,
    help="Run only the first N instances of each scenario.",
)
@click.option("--seed", type=int, default=None, help="Override the suite seed.")
@click.option("--resume", is_flag=True, help="Skip runs already in --out.")
@click.option(
    "--time-limit",
    type=click.FloatRange(min=0, min_open=True),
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
    time_limit: float | None,
    record_dynamic: bool,
    quiet: bool,
) -> None:
    """Run every (instance x solver) of a suite and write Parquet results.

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
    from tqdm import tqdm

    from mapfbench.runner import plan_jobs, run_suite
    from mapfbench.scenario import load_suite

    try:
        suite = load_suite(suite_path, seed=seed)
    except (MapfbenchError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    total = len(plan_jobs(suite, solvers or None, limit=limit))
    bar = tqdm(total=total, unit="run", disable=quiet, file=sys.stderr, dynamic_ncols=True)

    def progress(done: int, failures: int, todo: int) -> None:
        if bar.total != todo:
            bar.reset(total=todo)
        bar.n = done
        bar.set_postfix(failures=failures, refresh=False)
        bar.refresh()

    try:
        summary = run_suite(
            suite,
            out,
            solvers=solvers or None,
            jobs=jobs,
            limit=limit,
            time_limit=time_limit,
            resume=resume,
            record_dynamic=record_dynamic,
            progress=progress,
            command=" ".join(sys.argv),
            backend=backend,
            ray_address=ray_address,
        )
    except (FileExistsError, MapfbenchError) as exc:
        bar.close()
        raise click.ClickException(str(exc)) from None
    except KeyboardInterrupt:
        bar.close()
        click.echo(f"interrupted; finished runs are in {out} (continue with --resume)", err=True)
        sys.exit(130)
    finally:
        bar.close()
    click.echo(
        f"{summary.ran} runs ({summary.skipped} skipped as done), {summary.errors} errors or "
        f"timeouts, {summary.unsolved} unsolved -> {summary.out}"
    )


@main.command(context_settings=CONTEXT)
def solvers() -> None:
    """List registered solvers with kind, observability and parameters.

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
    width = max(len(n) for n in infos)
    for name, info in infos.items():
        obs = info.observability if info.kind == "policy" else "-"
        params = ", ".join(
            f"{p.name}: {p.type.__name__} = {p.default!r}" for p in info.parameters.values()
        )
        click.echo(f"{name:<{width}}  {info.kind:<7}  {obs:<6}  {params or '(no parameters)'}")


@main.command(context_settings=CONTEXT)
@click.argument(
    "directories",
    nargs=-1,
    required=True,
    type=click.Path(file_okay=False, exists=True, path_type=Path),
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["markdown", "csv", "html"]),
    default="markdown",
    show_default=True,
)
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Write to a file.")
@click.option(
    "--figures",
    "figures_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Also write the figures as PNG here [markdown --out: OUT-STEM-figures/ beside it].",
)
@click.option("--no-figures", is_flag=True, help="Tables only.")
def report(
    directories: tuple[Path, ...],
    fmt: str,
    out: Path | None,
    figures_dir: Path | None,
    no_figures: bool,
) -> None:
    """Paper-style tables and figures of one or more results directories.

    Tables: rows scenarios, columns solvers, cells mean (std) of moving cost, detour
    percentage, flowtime and computing time, and success rates; the best value of each row in
    bold. Figures (needs matplotlib: pip install 'mapfbench[plot]'): for multi-robot
    scenarios robots reached versus time step and flowtime histograms (the paper's
    multi-robot figure); for single-robot scenarios moving-cost distributions. HTML embeds
    the figures in one self-contained file; markdown written with --out links PNG files
    beside it. Several directories combine (a baseline and a new solver's run); a run held
    by two of them shows its solver as SOLVER@DIRNAME.

    \b
    Examples:
      mapfbench report results/smoke
      mapfbench report results/single --format html --out single.html
      mapfbench report results/base results/g2rl --out report.md
      mapfbench report results/single --format csv --out single.csv
    """
    from mapfbench.report import build_report

    try:
        result = build_report(
            list(directories), fmt, out=out, figures_dir=figures_dir, figures=not no_figures
        )
    except (FileNotFoundError, OSError, ValueError) as exc:
        raise click.ClickException(str(exc)) from None
    for note in result.notes:
        click.echo(f"warning: {note}", err=True)
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(result.text)
        extra = f" and {len(result.figure_files)} figures" if result.figure_files else ""
        click.echo(f"wrote {out}{extra}")
    else:
        click.echo(result.text, nl=False)
        if result.figure_files:
            click.echo(f"wrote {len(result.figure_files)} figures to {figures_dir}", err=True)


@main.command(context_settings=CONTEXT)
@click.argument("baseline", type=click.Path(path_type=Path))
@click.argument("new", type=click.Path(path_type=Path))
@click.option(
    "--metric",
    "metrics",
    multiple=True,
    metavar="NAME:TOLERANCE",
    help="Check NAME with this tolerance: a number (absolute), N% (of the baseline) or off; "
    "repeatable.",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["text", "markdown"]),
    default="text",
    show_default=True,
)
@click.option(
    "--per-run",
    is_flag=True,
    help="Also judge every matched run on its own (offsetting changes within a scenario x "
    "solver then fail too).",
)
@click.option("--verbose", "-v", is_flag=True, help="Also list unchanged means.")
def compare(
    baseline: Path, new: Path, metrics: tuple[str, ...], fmt: str, per_run: bool, verbose: bool
) -> None:
    """Regression check: compare NEW results against BASELINE results.

    Runs are matched by (scenario, instance, solver). Per scenario x solver, the mean of
    each checked metric over the matched runs must not get worse by more than its tolerance.
    Defaults (deterministic solvers): status (a run that finished must still finish),
    success (rate), flowtime, moving_cost and detour_pct exact; makespan, collisions,
    reached_frac and the timings plan_time_s, step_time_ms, step_time_ms_max, wall_time_s
    ignored unless given. A run in BASELINE missing from NEW fails; a run only in NEW is
    listed as new. With --per-run every matched run is also judged on its own.

    Exit status: 0 no regression, 1 a regression or a missing run, 2 unusable input (no
    results, a bad --metric, or runs of other instances: regenerate the baseline).

    \b
    Examples:
      mapfbench compare scenarios/baselines/smoke results/smoke
      mapfbench compare base new --metric flowtime:2% --metric plan_time_s:0.5
      mapfbench compare base new --metric detour_pct:off --format markdown
    """
    from mapfbench.compare import CompareError, compare_results, format_comparison, resolve_checks

    try:
        checks = resolve_checks(metrics)
        result = compare_results(baseline, new, checks, per_run=per_run)
    except CompareError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    click.echo(format_comparison(result, fmt, verbose=verbose), nl=False)
    sys.exit(result.exit_code)


@main.command(context_settings=CONTEXT)
@click.argument(
    "directories",
    metavar="RESULTS...",
    nargs=-1,
    required=True,
    type=click.Path(file_okay=False, exists=True, path_type=Path),
)
@click.option("--solver", required=True, help="Solver label (A), as in the results.")
@click.option("--baseline", required=True, help="Solver label to compare against (B).")
@click.option(
    "--metric",
    "metrics",
    multiple=True,
    metavar="NAME",
    help="success or a numeric column of runs.parquet (flowtime, makespan, step_time_ms_mean,"
    " ...); repeatable [default: success, moving_cost_mean, detour_pct_mean].",
)
@click.option(
    "--confidence",
    type=click.FloatRange(0, 1, min_open=True, max_open=True),
    default=0.95,
    show_default=True,
    help="Coverage of the confidence intervals.",
)
@click.option(
    "--resamples",
    type=click.IntRange(min=100),
    default=10_000,
    show_default=True,
    help="Bootstrap resamples.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the bootstrap.")
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["text", "markdown", "csv"]),
    default="text",
    show_default=True,
)
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Write to a file.")
def paired(
    directories: tuple[Path, ...],
    solver: str,
    baseline: str,
    metrics: tuple[str, ...],
    confidence: float,
    resamples: int,
    seed: int,
    fmt: str,
    out: Path | None,
) -> None:
    """Paired comparison of two solvers per scenario, with bootstrap confidence intervals.

    Does A beat B beyond the noise of the instances? Runs of A and B on the same (scenario,
    instance) are paired (their seeds must agree); per scenario, and pooled over all of
    them, each metric's mean difference A - B gets a paired percentile bootstrap confidence
    interval, and the verdict says whether it excludes 0. Success is compared over every
    pair; cost metrics over the instances both solved, as the paper counts successful runs
    only. A and B may come from different directories; a label is as in the results or a
    bare solver name where that is unique.

    Exit status: 0 table written, 2 unusable input (no results, an unknown solver or
    metric, or pairs made on different instances).

    \b
    Examples:
      mapfbench paired results/single --solver g2rl --baseline global-replanning
      mapfbench paired results/g2rl results/gr --solver g2rl --baseline global-replanning \\
          --format markdown --out paired.md
      mapfbench paired results/multi --solver ecbs --baseline hca --metric success \\
          --metric flowtime --confidence 0.99
    """
    from mapfbench.paired import DEFAULT_METRICS, PairedError, format_paired, paired_differences

    try:
        table = paired_differences(
            list(directories),
            solver,
            baseline,
            metrics=metrics or DEFAULT_METRICS,
            confidence=confidence,
            resamples=resamples,
            rng=np.random.default_rng(seed),
        )
    except (PairedError, OSError) as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    text = format_paired(table, fmt)
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        click.echo(f"wrote {out}")
    else:
        click.echo(text, nl=False)


@main.command(context_settings=CONTEXT)
@click.argument("directory", type=click.Path(file_okay=False, exists=True, path_type=Path))
@click.option("--scenario", required=True, help="Scenario name.")
@click.option("--instance", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--solver", required=True, help="Solver label, as in the results.")
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="FILE.gif (needs Pillow, in the [plot] extra) or FILE.svg (SMIL animation).",
)
@click.option(
    "--frames",
    type=click.IntRange(min=2),
    default=None,
    help="Frames, evenly spaced over the run [default: one per step].",
)
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True),
    default=4.0,
    show_default=True,
    help="Frames per second.",
)
@click.option("--cell", type=click.IntRange(min=2), default=None, help="Pixels per cell.")
@click.option(
    "--hold",
    type=click.FloatRange(min=0),
    default=1.0,
    show_default=True,
    help="Seconds the last frame stays before the loop restarts.",
)
@click.option(
    "--suite",
    "suite_file",
    type=click.Path(dir_okay=False, exists=True, path_type=Path),
    default=None,
    help="Suite file of the run [default: the one named in the results' provenance].",
)
@click.option(
    "--strict",
    is_flag=True,
    help="Fail instead of drawing obstacles that may differ from the run.",
)
def render(
    directory: Path,
    scenario: str,
    instance: int,
    solver: str,
    out: Path,
    frames: int | None,
    fps: float,
    cell: int | None,
    hold: float,
    suite_file: Path | None,
    strict: bool,
) -> None:
    """Animate one run: map, dynamic obstacles, robots with their goals and, where the solver
    recorded it (G2RL), the remaining guidance.

    The instance is rebuilt from the suite and the recorded paths are replayed in the
    simulator, which regenerates the dynamic obstacles. A move that was rolled back next to
    an obstacle can make the regenerated obstacles drift from the run; results recorded with
    `mapfbench run --record-dynamic` are always exact (such frames are marked otherwise).

    \b
    Examples:
      mapfbench render results/smoke --scenario random-dynamic --solver local-replanning \\
          --out run.gif
      mapfbench render results/multi --scenario random-64 --instance 3 --solver g2rl \\
          --out run.svg --frames 50 --fps 10
    """
    from mapfbench.figures import MissingDependencyError
    from mapfbench.render import render as draw
    from mapfbench.replay import ReplayError, load_replay

    if out.suffix.lower() not in (".gif", ".svg"):
        raise click.BadParameter(f"{out}: write a .gif or an .svg", param_hint="--out")
    try:
        rep = load_replay(directory, scenario, instance, solver, suite=suite_file)
    except (ReplayError, MapfbenchError, OSError) as exc:
        raise click.ClickException(str(exc)) from None
    for note in rep.notes:
        click.echo(f"note: {note}", err=True)
    if strict and not rep.exact:
        raise click.ClickException("the replay is not exact (--strict)")
    try:
        n = draw(rep, out, frames=frames, fps=fps, cell=cell, hold=hold)
    except MissingDependencyError as exc:
        raise click.ClickException(str(exc)) from None
    click.echo(f"wrote {out} ({n} frames, {rep.steps} steps, obstacles from {rep.source})")


@main.command(context_settings=CONTEXT)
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
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--name", default=None, help="File stem [default: FAMILY-HxW-sSEED].")
@click.option(
    "--out-dir",
    type=click.Path(file_okay=False, path_type=Path),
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
    from mapfbench.formats import write_map, write_scen
    from mapfbench.generators import generate_map, place_agents
    from mapfbench.problem import stream_rng

    stem = name or f"{family}-{height}x{width}-s{seed}"
    out_dir.mkdir(parents=True, exist_ok=True)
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


@main.command(context_settings=CONTEXT)
@click.argument("suite_file", type=click.Path(dir_okay=False, path_type=Path))
def validate(suite_file: Path) -> None:
    """Check a suite file and the maps and scen files it names, without running anything.

    Prints every problem as FILE:LINE: MESSAGE and exits 1 if there is any.

    \b
    Example:
      mapfbench validate scenarios/paper/single.toml
    """
    from mapfbench.scenario import check_suite

    try:
        problems = check_suite(suite_file)
    except (FormatError, OSError) as exc:
        problems = [str(exc)]
    for p in problems:
        click.echo(p, err=True)
    if problems:
        raise SystemExit(1)
    click.echo(f"{suite_file}: ok")


if __name__ == "__main__":  # pragma: no cover
    main()
