"""Planner speed: CBS, ECBS (w = 1.3 and 1.03) and HCA* on libMultiRobotPlanning-like instances.

Run ``python benchmarks/planners.py`` (default: 2 instances per size, 60 s limit, under
about 5 minutes on a shared 2-core machine; ``--quick``: one instance of 10 agents per
solver, seconds, for CI). Instances follow libMultiRobotPlanning's
benchmark: a 32x32 grid with 204 random obstacle cells (about 20%, the largest free
component kept connected), agents that stay at their goals, random distinct starts and
goals. For 10, 20, 30, 50 and 100 agents it prints, per solver, the instances solved
within the time limit (each plan checked in the simulator), the mean sum of costs, the
mean lower bound (ECBS), the mean and largest planning time of the solved ones, and the
mean high- and low-level expansions; then the speed targets of an earlier round, stated
in seconds on this machine. The C++ references, measured beside ours on the same
instances, are ``benchmarks/references.py``.

A solver is not run at a size after a size where it solved nothing, and CBS not above
50 agents unless ``--full``. ``--full`` runs every
solver at every size with 10 instances. ``--multi K`` adds the paper's multi-robot suite
(``scenarios/paper/multi.toml``, first K instances of each map) for ECBS (w = 1.03) and
HCA*, through the runner, printing success rate and mean planning time.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mapfbench.actions import path_actions
from mapfbench.generators import place_agents, random_map
from mapfbench.problem import Problem
from mapfbench.sim import Simulator
from mapfbench.solvers import NoSolution, Planner, make

__all__ = ["main"]

SOLVERS = ("cbs", "ecbs:w=1.3", "ecbs:w=1.03", "hca")
SIZES = (10, 20, 30, 50, 100)
OBSTACLES = 204


def instance(agents: int, index: int) -> Problem:
    """Instance ``index`` with ``agents`` agents (seeded by both)."""
    rng = np.random.default_rng([agents, index, 32])
    grid = random_map(32, 32, OBSTACLES / 1024, rng)
    starts, goals = place_agents(grid, agents, rng)
    return Problem(
        grid, starts, goals, max_steps=512, at_goal="stay", seed=index, name=f"{agents}#{index}"
    )


def accepted(problem: Problem, paths: list[list[tuple[int, int]]]) -> bool:
    """True if the simulator executes the plan without a conflict and all agents arrive."""
    sim = Simulator(problem)
    arrays = [np.asarray(p, dtype=np.int64) for p in paths]
    for t in range(max(len(p) for p in paths) - 1):
        acts = [path_actions(p, t) for p in arrays]
        sim.step(np.array(acts, dtype=np.int64))
        if sim.step_conflicts:
            return False
    return bool(sim.reached().all())


@dataclass
class Cell:
    """Results of one solver at one size."""

    tried: int = 0
    solved: int = 0
    times: list[float] = field(default_factory=list)
    costs: list[int] = field(default_factory=list)
    lbs: list[float] = field(default_factory=list)
    hl: list[float] = field(default_factory=list)
    ll: list[float] = field(default_factory=list)
    invalid: int = 0


def run_one(spec: str, problem: Problem, limit: float, cell: Cell) -> None:
    solver = make(spec)
    assert isinstance(solver, Planner)
    gc.collect()
    t0 = time.perf_counter()
    try:
        paths = solver.plan(problem, t0 + limit)
    except (TimeoutError, NoSolution):
        paths = None
    dt = time.perf_counter() - t0
    cell.tried += 1
    stats = solver.stats()
    if paths is None:
        return
    if not accepted(problem, paths):
        cell.invalid += 1
        return
    cell.solved += 1
    cell.times.append(dt)
    cell.costs.append(sum(len(p) - 1 for p in paths))
    if "lb" in stats:
        cell.lbs.append(float(stats["lb"]))
    cell.hl.append(float(stats.get("hl_expanded", 0)))
    cell.ll.append(float(stats.get("ll_expanded", 0)))


def _mean(xs: list[float] | list[int], fmt: str) -> str:
    return format(statistics.fmean(xs), fmt) if xs else "-"


def sweep(args: argparse.Namespace) -> dict[tuple[str, int], Cell]:
    results: dict[tuple[str, int], Cell] = {}
    head = (
        f"{'agents':>6} {'solver':<12} {'solved':>7} {'cost':>8} {'LB':>8} "
        f"{'time s':>8} {'max s':>8} {'HL exp':>9} {'LL exp':>11}"
    )
    print(head)
    print("-" * len(head))
    for n in args.sizes:
        for spec in args.solvers:
            prev = [results[(spec, m)] for m in args.sizes if m < n and (spec, m) in results]
            if prev and prev[-1].solved == 0:
                print(f"{n:>6} {spec:<12} {'skipped (solved none at a smaller size)':>40}")
                continue
            if spec.startswith("cbs") and n > 50 and not args.full:
                print(f"{n:>6} {spec:<12} {'skipped (--full runs it)':>40}")
                continue
            cell = results[(spec, n)] = Cell()
            for k in range(args.instances):
                run_one(spec, instance(n, k), args.time_limit, cell)
            solved = f"{cell.solved}/{cell.tried}" + ("!" if cell.invalid else "")
            print(
                f"{n:>6} {spec:<12} {solved:>7} {_mean(cell.costs, '.1f'):>8} "
                f"{_mean(cell.lbs, '.1f'):>8} {_mean(cell.times, '.3f'):>8} "
                f"{(format(max(cell.times), '.3f') if cell.times else '-'):>8} "
                f"{_mean(cell.hl, '.0f'):>9} {_mean(cell.ll, '.0f'):>11}",
                flush=True,
            )
    return results


Verdict = tuple[bool, str] | None
"""Whether a target is met and the figures that say so; None where it was not measured."""


def _ecbs_fast(c: Cell, limit: float) -> Verdict:
    if not c.times:
        return None
    t = statistics.fmean(c.times)
    return c.solved == c.tried and t <= 4 * 0.25, f"mean {t:.3f} s, {c.solved}/{c.tried} solved"


def _ecbs_solved(c: Cell, limit: float) -> Verdict:
    mx = max(c.times) if c.times else float("inf")
    return c.solved == c.tried and mx <= 10.0, f"{c.solved}/{c.tried}, max {mx:.3f} s"


def _cbs_solved(c: Cell, limit: float) -> Verdict:
    return c.solved == c.tried, f"{c.solved}/{c.tried} within {limit:g} s"


TARGETS: tuple[tuple[tuple[str, int], str, Callable[[Cell, float], Verdict]], ...] = (
    (("ecbs:w=1.3", 100), "ECBS w=1.3, 100 agents: mean at most 1 s", _ecbs_fast),
    (("ecbs:w=1.03", 50), "ECBS w=1.03, 50 agents: solved within 10 s", _ecbs_solved),
    (("cbs", 30), "CBS solves 30 agents", _cbs_solved),
)
"""The issue's speed targets: the (solver, agents) cell, its name, its judge."""


def targets(results: dict[tuple[str, int], Cell], limit: float) -> bool:
    """Print the issue's speed targets; True if all that were measured are met."""
    ok = True
    print("\ntargets (this machine):")

    def line(name: str, met: bool | None, detail: str) -> None:
        nonlocal ok
        mark = "n/a" if met is None else ("met" if met else "MISSED")
        ok &= met is not False
        print(f"  {name:<46} {mark:<7} {detail}")

    for key, name, judge in TARGETS:
        c = results.get(key)
        verdict = judge(c, limit) if c and c.tried else None
        if verdict is None:
            line(name, None, "not run")
        else:
            line(name, *verdict)
    return ok


def multi(k: int, limit: float) -> None:
    """The paper's multi-robot suite: success and mean planning time, via the runner."""
    from mapfbench.runner import plan_jobs, run_job
    from mapfbench.scenario import load_suite
    from mapfbench.solvers import parse_spec

    path = Path(__file__).resolve().parent.parent / "scenarios" / "paper" / "multi.toml"
    suite = load_suite(path)
    specs = [parse_spec("ecbs:w=1.03"), parse_spec("hca")]
    print(f"\npaper multi-robot suite ({path.name}, first {k} instances per map, {limit:g} s):")
    print(f"{'scenario':<12} {'solver':<12} {'success':>9} {'mean plan s':>12} {'max s':>8}")
    rows: dict[tuple[str, str], list[dict[str, object]]] = {}
    for job in plan_jobs(suite, specs, limit=k, time_limit=limit):
        rows.setdefault((job.scenario.name, job.solver.label), []).append(run_job(job).run)
    for (scenario, label), rs in rows.items():
        times = [float(str(r["plan_time_s"])) for r in rs if r.get("plan_time_s") is not None]
        succ = sum(bool(r.get("success")) for r in rs)
        print(
            f"{scenario:<12} {label:<12} {succ:>4}/{len(rs):<4} "
            f"{_mean(times, '.3f'):>12} {(format(max(times), '.3f') if times else '-'):>8}"
        )


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns 1 if a measured target is missed or a plan is invalid."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=None, help="per size (2; --full: 10)")
    ap.add_argument("--time-limit", type=float, default=60.0, help="seconds per run (60)")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS))
    ap.add_argument("--full", action="store_true", help="every solver at every size, 10 each")
    ap.add_argument(
        "--multi",
        type=int,
        default=0,
        metavar="K",
        help="also run K instances per map of the paper's multi-robot suite",
    )
    ap.add_argument("--quick", action="store_true", help="1 instance of 10 agents (CI)")
    args = ap.parse_args(argv)
    if args.quick:
        args.instances, args.sizes, args.time_limit = 1, [SIZES[0]], 30.0
    if args.instances is None:
        args.instances = 10 if args.full else 2
    print(
        f"instances: 32x32, {OBSTACLES} random obstacles, agents stay at goals; "
        f"{args.instances} per size, limit {args.time_limit:g} s"
    )
    t0 = time.perf_counter()
    results = sweep(args)
    ok = targets(results, args.time_limit)
    ok &= all(c.invalid == 0 for c in results.values())
    if args.multi:
        multi(args.multi, 120.0)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
