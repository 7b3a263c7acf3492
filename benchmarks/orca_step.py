"""Decision time of Discrete-ORCA per robot-step on the paper's multi-robot instances.

Run: ``python benchmarks/orca_step.py [--instances N] [--solver-args k=v,...]`` (``--quick``:
the first 5 steps of one instance per scenario, seconds, for CI). For each
scenario of ``scenarios/paper/multi.toml`` (40x40 regular with 32 robots, random with 64,
free with 128) it runs the policy on the first N instances as the runner does and times
``act()`` (half-planes built with numpy for all robots at once, then one small linear
program per robot). Columns: ``ms/robot-step``, the mean over steps of the step's time
divided by the robots deciding (the runner's ``step_time_ms_mean``) and its 95th
percentile; ``weighted``, all time over all robot-steps; ``ms/step``, the time of a
whole step (all robots); the share spent in the linear programs, the constraints per
robot and the rate of 3-D fallbacks.

Target: under 1 ms per robot-step on one core. Paper, Table "Multi-robot path planning
results": Discrete-ORCA 2.064 / 1.233 / 1.480 ms (regular / random / free), normalized
by the average flowtime, on the authors' machine.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

import baselines.orca as orca_module
from baselines.orca import DiscreteORCA
from mapfbench.scenario import build_problem, load_suite
from mapfbench.sim import Simulator
from mapfbench.solvers import parse_spec

__all__ = ["main", "measure"]

SUITE = Path(__file__).resolve().parent.parent / "scenarios" / "paper" / "multi.toml"
PAPER_MS = {"regular-32": 2.064, "random-64": 1.233, "free-128": 1.480}
"""Discrete-ORCA computing time (ms) in the paper's multi-robot table."""
QUICK_STEPS = 5
"""Steps of each run in ``--quick`` mode."""


class _SolveTimer:
    """Wraps the per-robot linear program to time it and count its constraints."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.calls = 0
        self.constraints = 0
        self._solve = orca_module.solve_lists

    def __call__(self, *args: Any) -> tuple[float, float, bool]:
        """``solve_lists(nx, ny, b, num_hard, max_speed, ox, oy)``, timed and counted."""
        t0 = time.perf_counter()
        out = self._solve(*args)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        self.constraints += len(args[2])  # b: one offset per constraint
        return out


def measure(
    scenario_name: str, instances: int, kwargs: dict[str, Any], max_steps: int | None = None
) -> dict[str, float]:
    """The figures of the module doc for one scenario; ``max_steps``: at most that many a run."""
    suite = load_suite(SUITE)
    scenario = next(s for s in suite.scenarios if s.name == scenario_name)
    per_robot_ms: list[float] = []
    robot_steps = 0
    steps = 0
    total = 0.0
    fallbacks = 0
    timer = _SolveTimer()
    orca_module.solve_lists = timer  # type: ignore[assignment]
    try:
        for index in range(instances):
            problem = build_problem(suite, scenario, index)
            policy = DiscreteORCA(**kwargs)
            policy.reset(problem)
            sim = Simulator(problem)
            while not sim.done and (max_steps is None or sim.t < max_steps):
                obs = sim.observe(policy.observability, policy.radius)
                active = int(sim.active.sum())
                t0 = time.perf_counter()
                actions = policy.act(obs)
                dt = time.perf_counter() - t0
                sim.step(actions)
                total += dt
                robot_steps += active
                steps += 1
                per_robot_ms.append(dt * 1e3 / max(active, 1))
            fallbacks += int(policy.stats()["lp_fallbacks"])
    finally:
        orca_module.solve_lists = timer._solve
    ms = np.array(per_robot_ms)
    return {
        "ms_mean": float(ms.mean()),
        "ms_p95": float(np.percentile(ms, 95)),
        "ms_weighted": total * 1e3 / robot_steps,
        "ms_per_step": total * 1e3 / max(steps, 1),
        "solve_share": timer.seconds / total,
        "constraints": timer.constraints / max(timer.calls, 1),
        "fallback_pct": 100.0 * fallbacks / max(robot_steps, 1),
        "robot_steps": robot_steps,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=5, help="instances per scenario")
    parser.add_argument("--solver-args", default="", help="DiscreteORCA parameters, k=v,...")
    parser.add_argument("--quick", action="store_true", help="5 steps of 1 instance each (CI)")
    args = parser.parse_args(argv)
    steps = QUICK_STEPS if args.quick else None
    if args.quick:
        args.instances = 1
    kwargs = parse_spec(f"orca:{args.solver_args}").kwargs() if args.solver_args else {}
    print(f"Discrete-ORCA {kwargs or '(defaults)'}, {args.instances} instances per scenario")
    print(
        f"{'scenario':<12} {'ms/robot-step':>13} {'p95':>6} {'weighted':>9} {'ms/step':>8} "
        f"{'paper':>6} {'LP share':>8} {'constr/robot':>12} {'fallback%':>9} {'robot-steps':>11}"
    )
    for name, paper in PAPER_MS.items():
        r = measure(name, args.instances, kwargs, steps)
        print(
            f"{name:<12} {r['ms_mean']:>13.3f} {r['ms_p95']:>6.3f} {r['ms_weighted']:>9.3f} "
            f"{r['ms_per_step']:>8.3f} {paper:>6.3f} {100 * r['solve_share']:>7.0f}% "
            f"{r['constraints']:>12.1f} {r['fallback_pct']:>9.2f} {r['robot_steps']:>11d}"
        )


if __name__ == "__main__":
    main()
