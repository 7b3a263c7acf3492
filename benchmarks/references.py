"""Planner speed against the C++ references EECBS and CBSH2-RTC on the shipped MovingAI instances.

Run ``python benchmarks/references.py --eecbs PATH --cbsh2rtc PATH`` with the paths of the
two reference binaries (built outside this repository from their public sources); either may
be left out, and without both only ours run. Each instance is the first ``k`` rows of a
shipped scen file (``movingai:MAP-random-N``, agents stay at their goals, at most
``4 * (height + width)`` steps). For each instance and solver it runs ours in this process
and the reference as a child process on the same map and scen file, and prints the CPU
time of each (ours: ``time.process_time`` around ``plan``; the reference:
``getrusage(RUSAGE_CHILDREN)`` before and after), the ratio, both sums of costs (ours checked
in the simulator) and whether they are equal. ``ecbs:w=W`` is compared with EECBS
``--suboptimality W`` (both bounded-suboptimal, so their costs may differ within the bound),
``cbs`` with CBSH2-RTC (both optimal: the costs must be equal).

``--python-too`` also times our planners on the Python reference of the search core
(``baselines.native``), the "before" column of the compiled core, and prints the speed-up
(``python s / ours s``); with ``--solvers hca pibt lacam:star=false`` (no reference for
them) it measures the compiled core on the other planners (``pibt`` runs as
``PIBTPlanner``; LaCAM* itself searches on until the limit, so time its first plan,
``star=false``). ``--repeat N`` runs each N times and reports the least CPU time (the
first run in a process also pays its one-time costs). ``--quick`` (CI): one tiny instance,
ours only, a few seconds.
"""

from __future__ import annotations

import argparse
import csv
import gc
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from baselines import native
from baselines.pibt import PIBT, PIBTPlanner
from mapfbench import movingai
from mapfbench.formats import read_map, read_scen
from mapfbench.interchange.check import check_plan
from mapfbench.interchange.plans import Plan
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution, Planner, make, parse_spec

__all__ = ["main"]

SOLVERS = ("ecbs:w=1.03", "ecbs:w=1.2", "cbs")
INSTANCES = ("random-32-32-20:30", "random-32-32-20:50", "warehouse-10-20-10-2-1:100",
             "room-32-32-4:30")  # fmt: skip
"""``MAP:K`` of the default run."""


@dataclass(frozen=True)
class Instance:
    """The first ``agents`` rows of a shipped scen file, as files and as a problem."""

    map_path: Path
    """The shipped ``.map`` file."""
    scen_path: Path
    """The shipped ``.scen`` file."""
    agents: int
    """How many of its rows."""
    problem: Problem
    """The same instance for our planners."""


@dataclass(frozen=True)
class Outcome:
    """One solver's run on one instance."""

    cpu_s: float | None
    """CPU seconds; None if the run failed or passed the limit."""
    cost: int | None
    """Sum of costs of the plan; None without one, or if it leaves an agent short of its goal."""
    note: str = ""
    """Why there is no cost (``timeout``, ``no solution``, ``unsolved``, ``invalid plan``)."""


def instance(map_name: str, agents: int, scen: int) -> Instance:
    """The instance ``agents`` of ``movingai:MAP-random-SCEN``."""
    map_path = movingai.resolve(movingai.PREFIX + map_name, "map")
    scen_path = movingai.resolve(f"{movingai.PREFIX}{map_name}-random-{scen}", "scen")
    grid = read_map(map_path)
    entries = read_scen(scen_path)
    if agents > len(entries):
        raise SystemExit(f"{scen_path}: {len(entries)} rows, fewer than k={agents}")
    rows = entries[:agents]
    problem = Problem(
        grid,
        np.array([e.start for e in rows], dtype=np.int64),
        np.array([e.goal for e in rows], dtype=np.int64),
        max_steps=4 * (grid.height + grid.width),
        at_goal="stay",
        seed=0,
        name=f"{map_name}-random-{scen} k={agents}",
    )
    return Instance(map_path, scen_path, agents, problem)


def run_ours(spec: str, inst: Instance, limit: float) -> Outcome:
    """Our planner ``spec`` in this process; the plan is checked in the simulator."""
    solver = make(spec)
    if isinstance(solver, PIBT):  # the policy, rolled forward as a planner
        solver = PIBTPlanner(seed=solver.seed, swap=solver.swap)
    assert isinstance(solver, Planner)
    gc.collect()
    t0 = time.process_time()
    try:
        paths = solver.plan(inst.problem, time.perf_counter() + limit)
    except TimeoutError:
        return Outcome(None, None, "timeout")
    except NoSolution:
        return Outcome(None, None, "no solution")
    cpu = time.process_time() - t0
    horizon = max(len(p) for p in paths)
    positions = np.array([[p[min(t, len(p) - 1)] for p in paths] for t in range(horizon)])
    plan = Plan(source=inst.problem.name, agents=len(paths), positions=positions)
    p = inst.problem
    verdict = check_plan(p.grid, p.starts, p.goals, plan, name=p.name)
    if verdict.violation is not None and verdict.violation.kind == "goal":
        return Outcome(cpu, None, "unsolved")  # a planner that stopped short (PIBT)
    if verdict.cost is None:
        return Outcome(None, None, f"invalid plan ({verdict.violation})")
    return Outcome(cpu, verdict.cost)


def reference_command(spec: str, binaries: dict[str, Path]) -> list[str] | None:
    """The reference binary and its options for our ``spec``; None if not given."""
    parsed = parse_spec(spec)
    if parsed.name == "ecbs" and "eecbs" in binaries:
        w = parsed.kwargs().get("w", 1.2)  # ECBS's default, as EECBS's
        return [str(binaries["eecbs"]), f"--suboptimality={w}"]
    if parsed.name == "cbs" and "cbsh2rtc" in binaries:
        return [str(binaries["cbsh2rtc"])]
    return None


def run_reference(command: list[str], inst: Instance, limit: float) -> Outcome:
    """The reference on the same map and scen file, timed by the children's CPU time."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "stats.csv"
        args = [*command, "-m", str(inst.map_path), "-a", str(inst.scen_path)]
        args += ["-k", str(inst.agents), "-t", f"{limit:g}", "-o", str(out), "-s", "0"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        try:
            subprocess.run(args, stdout=subprocess.DEVNULL, check=True, timeout=limit + 60)
        except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
            return Outcome(None, None, f"failed ({exc})")
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        with out.open(newline="") as fh:
            row = list(csv.DictReader(fh))[-1]
    cost = int(float(row["solution cost"]))
    if cost < 0 or float(row["runtime"]) >= limit:
        return Outcome(None, None, "timeout")
    return Outcome(cpu, cost)


def best_of(repeat: int, run: Callable[[], Outcome]) -> Outcome:
    """``run`` up to ``repeat`` times, with the least CPU time (as ``timeit`` reports):
    the first run also pays one-time costs of the process. A run without a time ends it."""
    best = run()
    for _ in range(repeat - 1):
        if best.cpu_s is None:
            break
        again = run()
        if again.cpu_s is None or again.cost != best.cost:
            return again  # a run that differs from the first is reported, not hidden
        best = min(best, again, key=lambda o: o.cpu_s or 0.0)
    return best


def _seconds(o: Outcome | None) -> str:
    if o is None:
        return "-"
    return f"{o.cpu_s:.3f}" if o.cpu_s is not None else o.note


def _cost(o: Outcome | None) -> str:
    if o is None or o.cost is None:
        return o.note if o is not None and o.note == "unsolved" else "-"
    return str(o.cost)


def _ratio(ours: Outcome, ref: Outcome | None) -> str:
    if ref is None or ours.cpu_s is None or ref.cpu_s is None or ref.cpu_s <= 0:
        return "-"
    return f"{ours.cpu_s / ref.cpu_s:.1f}x"


def _equal(ours: Outcome, ref: Outcome | None) -> str:
    if ref is None or ours.cost is None or ref.cost is None:
        return "-"
    return "yes" if ours.cost == ref.cost else "no"


def main(argv: list[str] | None = None) -> int:
    """Run the comparison and print its table; 1 if a plan is invalid or an optimal cost
    differs from the optimal reference's."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--eecbs", type=Path, help="path of the EECBS binary")
    ap.add_argument("--cbsh2rtc", type=Path, help="path of the CBSH2-RTC binary ('cbs')")
    ap.add_argument(
        "--instances", nargs="+", default=list(INSTANCES), metavar="MAP:K",
        help="shipped map and agent count (default: %(default)s)",
    )  # fmt: skip
    ap.add_argument("--scen", type=int, default=1, help="scen file random-N (1)")
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), help="ours (%(default)s)")
    ap.add_argument("--time-limit", type=float, default=60.0, help="seconds per run (60)")
    ap.add_argument("--python-too", action="store_true", help="also ours on the Python core")
    ap.add_argument(
        "--repeat", type=int, default=1, metavar="N",
        help="runs of each, the least CPU time reported (1)",
    )  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="one tiny instance, ours only (CI)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat {args.repeat}: at least 1")
    binaries = {k: getattr(args, k) for k in ("eecbs", "cbsh2rtc") if getattr(args, k)}
    if args.quick:
        args.instances, args.solvers, binaries = ["empty-16-16:6"], ["ecbs:w=1.2", "cbs"], {}
    for name, path in binaries.items():
        if not path.is_file():
            print(f"--{name} {path}: no such file", file=sys.stderr)
            return 2
    compiled = native.CORE
    print(f"search core: {'compiled' if compiled is not None else 'Python'}; "
          f"limit {args.time_limit:g} s; CPU seconds")  # fmt: skip
    head = f"{'instance':<38} {'solver':<12} {'ours s':>8} "
    head += f"{'python s':>9} {'speedup':>7} " if args.python_too else ""
    head += f"{'ref s':>8} {'ratio':>7} {'ours cost':>9} {'ref cost':>9} {'equal':>5}"
    print(head)
    print("-" * len(head))
    ok = True
    for item in args.instances:
        map_name, _, k = item.rpartition(":")
        inst = instance(map_name, int(k), args.scen)
        for spec in args.solvers:
            ours = best_of(args.repeat, partial(run_ours, spec, inst, args.time_limit))
            line = f"{inst.problem.name:<38} {spec:<12} {_seconds(ours):>8} "
            if args.python_too:
                with native.python_reference():
                    slow = best_of(args.repeat, partial(run_ours, spec, inst, args.time_limit))
                ok &= slow.cost == ours.cost or None in (slow.cost, ours.cost)
                line += f"{_seconds(slow):>9} {_ratio(slow, ours):>7} "
            command = reference_command(spec, binaries)
            ref = None
            if command:
                ref = best_of(args.repeat, partial(run_reference, command, inst, args.time_limit))
            ok &= not ours.note.startswith("invalid")
            if spec == "cbs" and _equal(ours, ref) == "no":
                ok = False
            line += f"{_seconds(ref):>8} {_ratio(ours, ref):>7} {_cost(ours):>9} "
            line += f"{_cost(ref):>9} {_equal(ours, ref):>5}"
            print(line, flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
