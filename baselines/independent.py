"""Independent A*: each agent's own shortest path, ignoring the others."""

from __future__ import annotations

import numpy as np

from mapfbench.errors import NoPathError
from mapfbench.grid import Position
from mapfbench.parameters import check_seed
from mapfbench.problem import Problem
from mapfbench.search import astar
from mapfbench.solvers import NoSolution, Planner

__all__ = ["IndependentAStar", "solver_rng"]


def solver_rng(problem: Problem, seed: int = 0) -> np.random.Generator:
    """The generator of a solver run: the instance's ``"solver"`` stream mixed with ``seed``.

    The same problem and seed always give the same draws; a different ``seed`` gives an
    independent stream on the same instance (for repeated runs of a randomized solver).
    """
    base = problem.rng("solver")
    return np.random.default_rng([int(seed), *base.integers(0, 2**32, size=2).tolist()])


class IndependentAStar(Planner):
    """Every agent's own shortest path on the static map, ignoring the other agents.

    A reference point rather than a MAPF solver: on crowded instances the paths conflict
    and the runner records the plan as ``invalid_plan``. Ties among shortest paths are
    broken at random from the instance's ``"solver"`` stream (mixed with ``seed``), so the
    plan is reproducible per instance.

    Parameters
    ----------
    seed : int, default 0
        Mixed into the instance's solver stream; change it to draw other shortest paths.
    """

    def __init__(self, *, seed: int = 0) -> None:
        self.seed = check_seed(seed)
        self._lengths: list[int] = []

    def plan(self, problem: Problem, deadline: float | None = None) -> list[list[Position]]:
        """One shortest path per agent, from its start to its goal.

        Raises
        ------
        NoSolution
            If some agent's goal cannot be reached from its start on the static map.
        TimeoutError
            If ``deadline`` (a ``time.perf_counter()`` value) passes during a search.
        """
        rng = solver_rng(problem, self.seed)
        grid = problem.grid
        paths: list[list[Position]] = []
        for i, (s, g) in enumerate(
            zip(problem.starts.tolist(), problem.goals.tolist(), strict=True)
        ):
            start: Position = (s[0], s[1])
            goal: Position = (g[0], g[1])
            try:
                paths.append(astar(grid, start, goal, rng=rng, deadline=deadline))
            except NoPathError:
                raise NoSolution(
                    f"{problem.name or 'instance'}: agent {i} cannot reach its goal {goal} "
                    f"from {start}"
                ) from None
        self._lengths = [len(p) - 1 for p in paths]
        return paths

    def stats(self) -> dict[str, float | int]:
        """``sum_of_costs`` of the last plan (sum of path lengths, before conflicts)."""
        return {"sum_of_costs": int(sum(self._lengths))} if self._lengths else {}
