"""Check a plan of any solver with the simulator's rules: its cost or its first conflict."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapfbench.actions import actions_of_moves
from mapfbench.grid import Grid
from mapfbench.interchange.plans import Plan, unroll_actions
from mapfbench.problem import Problem
from mapfbench.search import four_connected_lengths
from mapfbench.sim import Simulator

__all__ = ["CheckResult", "Violation", "check_plan", "plan_positions"]


def _xy(cell: tuple[int, int]) -> str:
    """A ``(row, col)`` cell as the tools write it, ``(x,y)``."""
    return f"({cell[1]},{cell[0]})"


@dataclass(frozen=True)
class Violation:
    """The first thing that breaks a plan.

    ``kind`` is ``vertex`` or ``swap`` (two agents), ``obstacle`` (a move off the map or
    into a static obstacle), ``jump`` (not a 4-connected move or a wait), ``start`` or
    ``goal`` (one agent), or ``blocked`` (a move the simulator refused for none of these
    reasons). ``t`` is the timestep at which it happens: the one at which the agents would
    share a cell (vertex) or end an exchange (swap).
    """

    kind: str
    t: int
    agents: tuple[int, ...]
    cell: tuple[int, int]
    """``(row, col)``."""
    expected: tuple[int, int] | None = None
    """``(row, col)`` the scen asks for (``start`` and ``goal``)."""

    def describe(self) -> str:
        """One line, cells as ``(x,y)`` (x = column, y = row)."""
        xy = _xy(self.cell)
        if self.kind in ("vertex", "swap"):
            a, b = self.agents
            return f"conflict at t={self.t} between agents {a} and {b} ({self.kind}) at {xy}"
        a = self.agents[0]
        want = f" {_xy(self.expected)}" if self.expected else ""
        what = {
            "obstacle": f"agent {a} moves into a static obstacle or off the map at {xy}",
            "jump": f"agent {a} jumps to {xy} (not a 4-connected move or a wait)",
            "start": f"agent {a} starts at {xy}, not at its start{want}",
            "goal": f"agent {a} ends at {xy}, not at its goal{want}",
            "blocked": f"agent {a} is blocked on its way to {xy}",
        }[self.kind]
        return f"{what} at t={self.t}"


@dataclass(frozen=True)
class CheckResult:
    """The verdict on a plan: its sum of costs and lower bound, or its first violation."""

    cost: int | None
    """Sum over agents of the timestep of its last arrival at its goal (None if invalid)."""
    lower_bound: int
    """Sum of the individual 4-connected shortest-path lengths."""
    makespan: int | None
    violation: Violation | None = None


def plan_positions(plan: Plan, starts: np.ndarray) -> np.ndarray:
    """Every agent's cell at every timestep ``(T + 1, n, 2)``; a Tracker plan is unrolled
    from ``starts`` and each agent waits after its last action."""
    if plan.positions is not None:
        return plan.positions
    assert plan.actions is not None
    return unroll_actions(starts, plan.actions)


def _explain(
    grid: Grid, before: np.ndarray, wanted: np.ndarray, moved: np.ndarray, t: int
) -> Violation:
    """Why the simulator rolled back some of the wanted moves of step ``t``."""
    stuck = [int(i) for i in np.flatnonzero(np.any(moved != wanted, axis=1))]
    for i in stuck:
        cell = (int(wanted[i, 0]), int(wanted[i, 1]))
        if not grid.is_free(cell):
            return Violation("obstacle", t + 1, (i,), cell)
    n = len(wanted)
    for i in stuck:
        for j in range(n):
            if j != i and np.array_equal(wanted[j], wanted[i]):
                a, b = sorted((i, j))
                return Violation("vertex", t + 1, (a, b), (int(wanted[i, 0]), int(wanted[i, 1])))
    for i in stuck:
        for j in range(n):
            if (
                j != i
                and np.array_equal(wanted[i], before[j])
                and np.array_equal(wanted[j], before[i])
            ):
                a, b = sorted((i, j))
                cell = before[a]
                return Violation("swap", t + 1, (a, b), (int(cell[0]), int(cell[1])))
    i = stuck[0]  # not reached under the simulator's rules; a safe answer all the same
    return Violation("blocked", t + 1, (i,), (int(wanted[i, 0]), int(wanted[i, 1])))


def check_plan(
    grid: Grid, starts: np.ndarray, goals: np.ndarray, plan: Plan, *, name: str = "plan"
) -> CheckResult:
    """Step ``plan`` through :class:`mapfbench.sim.Simulator` (classic MAPF: ``stay`` at
    goals, vertex and swap conflicts, static obstacles) and measure it.

    Parameters
    ----------
    grid : Grid
    starts, goals : numpy.ndarray, shape (n, 2)
        ``(row, col)`` of the instance (the first ``n`` rows of its scen file).
    plan : Plan
    name : str
        The instance's name in error messages (the scen file).

    Raises
    ------
    ValueError
        If the instance itself is invalid (shared starts or goals, blocked cells).
    """
    starts = np.asarray(starts, dtype=np.int64)
    goals = np.asarray(goals, dtype=np.int64)
    lower = int(four_connected_lengths(grid, starts, goals).sum())
    pos = plan_positions(plan, starts)
    horizon = pos.shape[0] - 1

    def fail(v: Violation) -> CheckResult:
        return CheckResult(cost=None, lower_bound=lower, makespan=None, violation=v)

    for i in range(len(starts)):
        if not np.array_equal(pos[0, i], starts[i]):
            cell = (int(pos[0, i, 0]), int(pos[0, i, 1]))
            want = (int(starts[i, 0]), int(starts[i, 1]))
            return fail(Violation("start", 0, (i,), cell, want))
    problem = Problem(grid, starts, goals, max_steps=max(horizon, 1), at_goal="stay", name=name)
    sim = Simulator(problem)
    for t in range(horizon):
        acts = actions_of_moves(pos[t + 1] - pos[t], other=-1)
        bad = np.flatnonzero(acts < 0)
        if len(bad):
            i = int(bad[0])
            return fail(
                Violation("jump", t + 1, (i,), (int(pos[t + 1, i, 0]), int(pos[t + 1, i, 1])))
            )
        sim.step(acts)
        if not np.array_equal(sim.positions, pos[t + 1]):
            return fail(_explain(grid, pos[t], pos[t + 1], sim.positions, t))
    away = np.flatnonzero(np.any(pos[-1] != goals, axis=1))
    if len(away):
        i = int(away[0])
        cell = (int(pos[-1, i, 0]), int(pos[-1, i, 1]))
        want = (int(goals[i, 0]), int(goals[i, 1]))
        return fail(Violation("goal", horizon, (i,), cell, want))
    arrivals = sim.arrival_step
    return CheckResult(
        cost=int(arrivals.sum()), lower_bound=lower, makespan=int(arrivals.max(initial=0))
    )
