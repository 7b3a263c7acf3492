"""What observation encoders and rewards see of an episode: the problem, the simulator, the step."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mapfbench.problem import Problem
from mapfbench.sim import Simulator

__all__ = ["EnvContext"]


@dataclass
class EnvContext:
    """One episode of an environment as encoders and rewards see it.

    Attributes
    ----------
    problem : Problem
        The instance of the episode.
    sim : Simulator
        The runner's simulator, stepped by the environment only.
    collided : numpy.ndarray of bool, shape (n,)
        Agents that counted a collision in the last step (all False after a reset).
    arrived : numpy.ndarray of bool, shape (n,)
        Agents that reached their goal in the last step.
    """

    problem: Problem
    sim: Simulator
    collided: np.ndarray
    arrived: np.ndarray
    _shared: dict[str, Any] = field(default_factory=dict)

    def shared(self, key: str, make: Callable[[], Any]) -> Any:
        """A per-episode object under ``key``, made by ``make()`` on first use.

        An encoder and a reward that need one state (G2RL's guidance) share it this way.
        """
        if key not in self._shared:
            self._shared[key] = make()
        return self._shared[key]
