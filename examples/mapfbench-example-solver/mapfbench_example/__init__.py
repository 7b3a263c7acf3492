"""A minimal mapfbench solver plugin: greedy descent of the goal's distance map."""

from __future__ import annotations

import numpy as np

from mapfbench.actions import IDLE
from mapfbench.observation import Observation
from mapfbench.parameters import check_int
from mapfbench.problem import Problem
from mapfbench.solvers import Policy

__all__ = ["GreedyDescent"]


class GreedyDescent(Policy):
    """Each agent steps to a neighbouring cell closer to its goal that no entity occupies now,
    and waits when there is none. Global observability; no search, no coordination.

    Parameters
    ----------
    patience : int, default 2
        Steps an agent waits behind an occupied cell before it tries a sideways move;
        at least 0.
    """

    observability = "global"

    def __init__(self, *, patience: int = 2) -> None:
        # Refuse a value outside the domain at construction, in one line naming it: a bool
        # or a float (NaN never compares) would silently change what the policy does.
        self.patience = check_int("patience", patience, at_least=0)

    def reset(self, problem: Problem) -> None:
        self.dist = problem.grid.distance_maps(problem.goals).reshape(problem.num_agents, -1)
        self.table = problem.grid.neighbor_table
        self.width = problem.grid.width
        self.waited = np.zeros(problem.num_agents, dtype=np.int64)
        self.rng = problem.rng("solver")

    def act(self, obs: Observation) -> np.ndarray:
        occupied = obs.occupied().ravel()
        actions = np.full(obs.num_agents, IDLE, dtype=np.int64)
        for i in np.nonzero(obs.active)[0]:
            cell = int(obs.positions[i, 0]) * self.width + int(obs.positions[i, 1])
            here = self.dist[i, cell]
            options = []
            for a, nxt in enumerate(self.table[cell]):
                if nxt < 0 or occupied[nxt]:
                    continue
                d = self.dist[i, nxt]
                if d >= 0 and (d < here or (self.waited[i] >= self.patience and d == here + 1)):
                    options.append((d, self.rng.random(), a))
            if options:
                actions[i] = min(options)[2]
                self.waited[i] = 0
            else:
                self.waited[i] += 1
        return actions
