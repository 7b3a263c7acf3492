"""A learned mapfbench solver: a Q-table on the ``local`` observation, trained in the env."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from mapfbench.env import LearnedPolicy

__all__ = ["N_ACTIONS", "N_STATES", "TABLE", "TabularAgent", "load_table", "state"]

N_ACTIONS = 5
"""Up, Down, Left, Right, Idle (``mapfbench.actions.Action``)."""
N_STATES = 9 * 16
"""The goal's direction (the signs of its row and column offsets) x the 4 blocked neighbours."""
TABLE = Path(__file__).with_name("q_table.json")
"""Where ``python -m mapfbench_example.train`` saves the trained Q-table."""

_NEIGHBOURS = ((0, 1), (2, 1), (1, 0), (1, 2))  # Up, Down, Left, Right in a radius-1 window


def state(obs: dict[str, np.ndarray]) -> int:
    """The table row of one ``local`` (radius 1) observation."""
    dr, dc = np.sign(obs["direction"]).astype(int) + 1
    blocked = obs["static"] | obs["dynamic"] | obs["agents"]
    bits = sum(int(blocked[r, c]) << k for k, (r, c) in enumerate(_NEIGHBOURS))
    return (int(dr) * 3 + int(dc)) * 16 + bits


def load_table(path: Path = TABLE) -> np.ndarray:
    """The saved Q-table, shape (N_STATES, N_ACTIONS); zeros (always Up) if none is saved."""
    if not path.exists():
        return np.zeros((N_STATES, N_ACTIONS))
    return np.asarray(json.loads(path.read_text()), dtype=np.float64)


class TabularAgent(LearnedPolicy):
    """Each robot takes the best action of a Q-table learned in the environment on what it
    sees of its 3x3 neighbourhood and the direction of its goal. Local observability.
    """

    observation = "local"
    observation_options: ClassVar[dict[str, Any]] = {"radius": 1}

    def __init__(self) -> None:
        self.q = load_table()

    def decide(self, observations: list[Any]) -> list[int]:
        return [int(np.argmax(self.q[state(o)])) for o in observations]
