"""Where an environment's episodes come from (a suite scenario or a Problem) and their metrics."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from mapfbench.metrics import agent_metrics, run_metrics
from mapfbench.problem import Problem
from mapfbench.scenario import ScenarioSpec, Suite, build_problem, load_suite
from mapfbench.search import four_connected_lengths
from mapfbench.sim import Simulator

__all__ = ["EpisodeSource", "agent_info", "episode_metrics"]


class EpisodeSource:
    """The instances an environment resets to: a scenario of a suite, or one fixed problem.

    Parameters
    ----------
    source : str, Path, Suite or Problem
        A suite file (or a loaded :class:`Suite`) with ``scenario``, or a :class:`Problem`.
    scenario : str, optional
        The scenario's name; may be omitted when the suite has one scenario.

    Raises
    ------
    ValueError
        Naming the suite file, if the scenario is unknown or missing.
    """

    def __init__(self, source: str | Path | Suite | Problem, scenario: str | None = None) -> None:
        self.suite: Suite | None = None
        self.scenario: ScenarioSpec | None = None
        self.problem: Problem | None = None
        if isinstance(source, Problem):
            if scenario is not None:
                raise ValueError("scenario= is for suite files, not for a Problem")
            self.problem = source
            return
        suite = source if isinstance(source, Suite) else load_suite(source)
        self.suite = suite
        if scenario is None:
            if len(suite.scenarios) != 1:
                names = ", ".join(sc.name for sc in suite.scenarios)
                raise ValueError(f"{suite.path}: name a scenario= (one of {names})")
            self.scenario = suite.scenarios[0]
        else:
            try:
                self.scenario = suite.scenario(scenario)
            except KeyError as exc:
                raise ValueError(f"{suite.path}: {exc.args[0]}") from None

    @property
    def instances(self) -> int:
        """Instances of the scenario (1 for a fixed problem)."""
        return self.scenario.instances if self.scenario is not None else 1

    @property
    def label(self) -> str:
        if self.problem is not None:
            return self.problem.name or "problem"
        assert self.suite is not None and self.scenario is not None
        return f"{self.suite.name}/{self.scenario.name}"

    def instance(self, index: int) -> Problem:
        """Instance ``index``: exactly the runner's instance of that index.

        Raises
        ------
        ValueError
            If ``index`` is not an instance of the scenario.
        """
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise ValueError(f"{self.label}: options['instance'] must be an int, got {index!r}")
        if not 0 <= index < self.instances:
            raise ValueError(
                f"{self.label}: instance {index} is not one of 0..{self.instances - 1}"
            )
        if self.problem is not None:
            return self.problem
        assert self.suite is not None and self.scenario is not None
        return build_problem(self.suite, self.scenario, int(index))

    def random(self, rng: np.random.Generator) -> Problem:
        """A random instance drawn with ``rng`` from the scenario's generators.

        A generated scenario gets a fresh suite seed (new agents, obstacles and, unless the
        map's seed is explicit, a new map); a scen-file scenario, a random row block. A fixed
        problem is returned as it is.
        """
        if self.problem is not None:
            return self.problem
        assert self.suite is not None and self.scenario is not None
        if self.scenario.agents.scen is not None:
            return build_problem(self.suite, self.scenario, int(rng.integers(self.instances)))
        suite = dataclasses.replace(self.suite, seed=int(rng.integers(2**31)))
        return build_problem(suite, self.scenario, int(rng.integers(self.instances)))


def agent_info(sim: Simulator, agent: int) -> dict[str, Any]:
    """What the runner records of one agent so far: collisions, arrival, steps."""
    arrival = int(sim.arrival_step[agent])
    return {
        "t": sim.t,
        "collisions": int(sim.collisions[agent]),
        "reached": bool(sim.reached()[agent]),
        "failed": bool(sim.failed[agent]),
        "arrival_step": arrival if arrival >= 0 else None,
    }


def episode_metrics(
    problem: Problem, sim: Simulator, shortest: np.ndarray | None = None
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The run row and the agent rows the runner would compute from the world now.

    ``moving_cost`` (per agent and mean) and the others as ``mapfbench.metrics`` defines
    them, for the steps made so far.
    """
    outcome = sim.outcome()
    if shortest is None:
        shortest = four_connected_lengths(problem.grid, problem.starts, problem.goals)
    return run_metrics(problem, outcome, shortest), agent_metrics(problem, outcome, shortest)
