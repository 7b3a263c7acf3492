"""Entity-steps per second of ``Simulator.step`` (and with observations) on one core, and POGEMA's.

Run: ``python benchmarks/sim_throughput.py`` (about a minute; ``--quick``: seconds, tiny step
counts). Cases: (a) 100x100 random map (static 0.15) with 5% dynamic obstacles and one agent,
(b) 40x40 random 0.15 with 64 agents, (c) 40x40 random 0.15 with 64 agents and 5% dynamic
obstacles. Agents take uniformly random actions and stay on their goals.

Peer figure, measured in the same run: POGEMA (``pip install pogema``; never a dependency of
this package; pogema 1.4.0 pins ``numpy<=1.26.4`` and ``pydantic<=1.9.1``, so install it in a
virtual environment of its own that sees this one's packages (``python -m venv
--system-site-packages``), there ``pip install --no-deps pogema==1.4.0 "pydantic<2"
gymnasium==0.28.1 jax-jumpy farama-notifications`` (numpy 2 works with it), and run the
benchmark with that environment's python) on case (b)'s sizes, 64 agents on a 40x40 random map
of density 0.15 with ``obs_radius = 7`` (15x15 observations), agents staying on their targets
(``on_target = "nothing"``, as ``at_goal = "stay"`` here), its default collision system.
POGEMA's step builds every agent's observation, so it is compared with our step plus the 15x15
local windows of every agent (``observe("local", 7).windows()``), like with like: the two are
measured in turn, ``--rounds`` times each (a quarter of ``--steps`` a round), and the best round
of each is compared, so a load that comes and goes on a shared machine weighs on both alike.
Without POGEMA the benchmark says so and prints no ratio.
"""

from __future__ import annotations

import argparse
import time
from types import ModuleType

import numpy as np

from mapfbench.dynamic import DynamicObstacles
from mapfbench.grid import Grid
from mapfbench.problem import Problem
from mapfbench.sim import Simulator

__all__ = ["load_pogema", "main", "measure", "measure_pogema", "random_problem"]

DENSITY = 0.15
"""Static obstacle density of every case (and of POGEMA's map)."""
RADIUS = 7
"""Observation radius: 15x15 windows, ours and POGEMA's."""
PEER_SIZE, PEER_AGENTS = 40, 64
"""Case (b)'s map side and agents, the sizes POGEMA is measured at."""


def random_problem(size: int, agents: int, dynamic: float, seed: int, max_steps: int) -> Problem:
    """A random map (15% obstacles) with agents on distinct cells of its largest component."""
    rng = np.random.default_rng(seed)
    blocked = rng.random((size, size)) < DENSITY
    grid = Grid(blocked)
    cells = np.argwhere(grid.largest_component())
    pick = rng.choice(len(cells), size=2 * agents, replace=False)
    starts, goals = cells[pick[:agents]], cells[pick[agents:]]
    return Problem(
        grid,
        starts,
        goals,
        max_steps=max_steps,
        at_goal="stay",  # agents stay in the world, so the entity count stays fixed
        dynamic_count=round(dynamic * grid.free_count),
        seed=seed,
        name=f"bench-{size}x{size}-{agents}",
    )


def measure(problem: Problem, steps: int, observe: str, seed: int) -> tuple[float, int]:
    """Seconds for ``steps`` steps (restarting when done) and the entity count.

    ``observe``: ``""`` (step only), ``"global"`` (``observe("global")`` each step) or
    ``"local"`` (``observe("local", 7).windows()``, 15x15 views of every agent, the kind of
    observation POGEMA builds every step).
    """
    sim = Simulator(problem)
    entities = problem.num_agents + (sim.dynamic.count if sim.dynamic is not None else 0)
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 5, size=(steps, problem.num_agents))
    elapsed = 0.0
    k = 0
    while k < steps:
        start = time.perf_counter()
        while k < steps and not sim.done:
            sim.step(actions[k])
            if observe == "global":
                sim.observe("global")
            elif observe == "local":
                sim.observe("local", RADIUS).windows()
            k += 1
        elapsed += time.perf_counter() - start
        if k < steps:
            sim = Simulator(problem)
    return elapsed, entities


def load_pogema() -> tuple[ModuleType | None, str]:
    """POGEMA if it can be imported, with its version; else None and why not (one line)."""
    try:
        import pogema
    except ImportError:
        return None, "POGEMA is not installed (pip install pogema)"
    except Exception as exc:  # an installed POGEMA that fails on import (e.g. its pydantic pin)
        first = str(exc).splitlines()[0] if str(exc) else ""
        return None, f"POGEMA is installed but does not import: {type(exc).__name__}: {first}"
    return pogema, f"POGEMA {getattr(pogema, '__version__', '?')}"


def measure_pogema(pogema: ModuleType, steps: int, seed: int) -> float:
    """POGEMA's agent-steps per second at case (b)'s sizes, its observations included.

    Random actions, resets (when every agent has finished or the episode's time is up)
    outside the clock, as :func:`measure` restarts its simulator.
    """
    config = pogema.GridConfig(
        num_agents=PEER_AGENTS,
        size=PEER_SIZE,
        density=DENSITY,
        obs_radius=RADIUS,
        on_target="nothing",
        max_episode_steps=steps,
        seed=seed,
    )
    env = pogema.pogema_v0(grid_config=config)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 5, size=(steps, PEER_AGENTS)).tolist()
    elapsed = 0.0
    k = 0
    while k < steps:
        start = time.perf_counter()
        done = False
        while k < steps and not done:
            _, _, terminated, truncated, _ = env.step(actions[k])
            done = all(terminated) or all(truncated)
            k += 1
        elapsed += time.perf_counter() - start
        if k < steps:
            env.reset(seed=seed)
    return PEER_AGENTS * steps / elapsed


def peer_line(problem: Problem, steps: int, rounds: int) -> str:
    """POGEMA's rate at case (b) and our ratio to it, or why it was not measured.

    ``problem`` is case (b); ours (step plus local windows) and POGEMA's are measured in
    turn, ``rounds`` times ``steps`` steps each, and the best of each is compared.
    """
    pogema, about = load_pogema()
    if pogema is None:
        return f"peer: {about}; no ratio"
    ours = theirs = 0.0
    for _ in range(rounds):
        elapsed, entities = measure(problem, steps, observe="local", seed=7)
        ours = max(ours, entities * steps / elapsed)
        theirs = max(theirs, measure_pogema(pogema, steps, seed=7))
    return (
        f"peer: {about}, {PEER_AGENTS} agents, {PEER_SIZE}x{PEER_SIZE}, density {DENSITY},"
        f" 15x15 observations, best of {rounds} x {steps:,} steps: {theirs:,.0f} agent-steps/s"
        f" (step with its observations); ours (b) step+local r7: {ours:,.0f};"
        f" ratio {ours / theirs:.1f}x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="peer comparison rounds")
    parser.add_argument("--quick", action="store_true", help="200 steps, small setup: seconds")
    args = parser.parse_args()
    steps = 200 if args.quick else args.steps
    rounds = 1 if args.quick else args.rounds
    cases = [
        ("(a) 100x100, 1 agent + 5% dynamic", random_problem(100, 1, 0.05, 1, steps)),
        ("(b) 40x40, 64 agents", random_problem(PEER_SIZE, PEER_AGENTS, 0.0, 2, steps)),
        ("(c) 40x40, 64 agents + 5% dynamic", random_problem(40, 64, 0.05, 3, steps)),
    ]
    print("entity-steps per second (agents + dynamic obstacles), one process")
    header = ("case", "entities", "step", "step+global", "step+local r7")
    print(f"{header[0]:<36} {header[1]:>8} {header[2]:>12} {header[3]:>12} {header[4]:>14}")
    results = {}
    for label, problem in cases:
        Simulator(problem)  # warm the obstacle cache and lazy grid tables
        rates = []
        for mode in ("", "global", "local"):
            elapsed, entities = measure(problem, steps, observe=mode, seed=7)
            rates.append(entities * steps / elapsed)
        results[label] = rates
        print(f"{label:<36} {entities:>8} {rates[0]:>12,.0f} {rates[1]:>12,.0f} {rates[2]:>14,.0f}")
    print(peer_line(cases[1][1], max(1, steps // 4), rounds))

    # Creating the obstacles (desired trajectories by BFS) is paid once per instance.
    grid = random_problem(100, 1, 0.0, 4, 10).grid
    counts = (100,) if args.quick else (round(0.05 * grid.free_count), 1000)
    for count in counts:
        start = time.perf_counter()
        DynamicObstacles.generate(grid, count, np.random.default_rng(0))
        elapsed = time.perf_counter() - start
        print(f"DynamicObstacles.generate, 100x100 random 0.15, {count} obstacles: {elapsed:.2f} s")


if __name__ == "__main__":
    main()
