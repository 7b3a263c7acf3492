"""mapfbench's own observation encoders (``local``, ``global``) and reward (``sparse``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from mapfbench.env.context import EnvContext
from mapfbench.observation import BLOCKED
from mapfbench.problem import Problem

if TYPE_CHECKING:  # gymnasium only where a space is asked for: encoders run without it
    from gymnasium import spaces

__all__ = ["GLOBAL_LAYERS", "LOCAL_LAYERS", "GlobalEncoder", "LocalEncoder", "SparseReward"]

LOCAL_LAYERS = ("static", "dynamic", "agents", "goal")
"""The window layers of the ``local`` observation, each (2r+1, 2r+1) uint8 0/1: static
obstacles (and cells off the map), dynamic obstacles, other agents, the agent's goal."""
GLOBAL_LAYERS = ("static", "dynamic", "agents", "self", "goal")
"""The channels of the ``global`` observation, (5, H, W) uint8 0/1."""


def _layers(codes: np.ndarray, agent: int, n: int) -> tuple[np.ndarray, ...]:
    """Static, dynamic and other-agent masks of entity codes (``Observation`` values)."""
    static = codes == BLOCKED
    dynamic = codes >= n
    agents = (codes >= 0) & (codes < n) & (codes != agent)
    return static, dynamic, agents


def _mask(shape: tuple[int, ...]) -> spaces.Box:
    from gymnasium import spaces

    return spaces.Box(0, 1, shape, dtype=np.uint8)


class LocalEncoder:
    """A square window of half-size ``radius`` around each agent (what a local policy sees).

    A dict of :data:`LOCAL_LAYERS`, plus ``direction``: the unit vector (row, col) from the
    agent to its goal, float32 (zeros on the goal).
    """

    def __init__(self, problem: Problem, radius: int = 7) -> None:
        if isinstance(radius, bool) or not isinstance(radius, int) or radius < 0:
            raise ValueError(f"observation 'local': radius must be an int >= 0, got {radius!r}")
        self.radius = radius

    def space(self) -> spaces.Dict:
        from gymnasium import spaces

        f = 2 * self.radius + 1
        layers: dict[str, spaces.Space[Any]] = {k: _mask((f, f)) for k in LOCAL_LAYERS}
        layers["direction"] = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        return spaces.Dict(layers)

    def reset(self, ctx: EnvContext) -> None:
        pass

    def encode(self, ctx: EnvContext, agents: np.ndarray) -> list[Any]:
        obs = ctx.sim.observe("local", self.radius)
        wins = obs.windows(agents)
        n, r = ctx.problem.num_agents, self.radius
        out = []
        for j, a in enumerate(agents.tolist()):
            static, dynamic, others = _layers(wins[j], a, n)
            rel = ctx.problem.goals[a] - obs.positions[a]
            goal = np.zeros_like(static)
            if (np.abs(rel) <= r).all():
                goal[rel[0] + r, rel[1] + r] = True
            norm = float(np.hypot(*rel))
            direction = (rel / norm if norm else np.zeros(2)).astype(np.float32)
            layers = (static, dynamic, others, goal)
            item: dict[str, np.ndarray] = {
                k: v.astype(np.uint8) for k, v in zip(LOCAL_LAYERS, layers, strict=True)
            }
            item["direction"] = direction
            out.append(item)
        return out


class GlobalEncoder:
    """The whole map, one channel per :data:`GLOBAL_LAYERS` entry, shape (5, H, W)."""

    def __init__(self, problem: Problem) -> None:
        self.shape = problem.grid.shape

    def space(self) -> spaces.Box:
        return _mask((len(GLOBAL_LAYERS), *self.shape))

    def reset(self, ctx: EnvContext) -> None:
        if ctx.problem.grid.shape != self.shape:
            raise ValueError(
                f"{ctx.problem.name}: map {ctx.problem.grid.shape}, the space is {self.shape}"
            )

    def encode(self, ctx: EnvContext, agents: np.ndarray) -> list[Any]:
        sim, problem = ctx.sim, ctx.problem
        codes = np.where(problem.grid.blocked, BLOCKED, sim.entity_map)
        positions = sim.positions
        out = []
        for a in agents.tolist():
            frame = np.zeros((len(GLOBAL_LAYERS), *self.shape), dtype=np.uint8)
            frame[:3] = _layers(codes, a, problem.num_agents)
            if sim.in_world[a]:
                frame[3, positions[a, 0], positions[a, 1]] = 1
            frame[4, problem.goals[a, 0], problem.goals[a, 1]] = 1
            out.append(frame)
        return out


class SparseReward:
    """``arrival`` (1.0) on the step an agent reaches its goal, 0 otherwise."""

    def __init__(self, problem: Problem, arrival: float = 1.0) -> None:
        self.arrival = float(arrival)

    def reset(self, ctx: EnvContext) -> None:
        pass

    def __call__(self, ctx: EnvContext, agents: np.ndarray) -> np.ndarray:
        return np.where(ctx.arrived[agents], self.arrival, 0.0)
