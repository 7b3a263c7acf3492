"""The stepping shared by the single-robot and the multi-robot environments."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mapfbench import canvas
from mapfbench.actions import IDLE
from mapfbench.env.context import EnvContext
from mapfbench.env.registry import observation_encoder, reward_function
from mapfbench.env.world import EpisodeSource, agent_info, episode_metrics
from mapfbench.problem import Problem
from mapfbench.scenario import Suite
from mapfbench.search import four_connected_lengths
from mapfbench.sim import Simulator

__all__ = ["RENDER_CELL_PX", "EnvCore"]

RENDER_CELL_PX = 8
"""Pixels per cell of ``render_mode="rgb_array"`` frames (``render_cell`` changes it)."""

RewardSpec = str | Callable[[EnvContext, np.ndarray], Any]


class EnvCore:
    """Episodes of one source in the runner's simulator, with an encoder and a reward.

    Parameters
    ----------
    source, scenario
        As for :class:`~mapfbench.env.world.EpisodeSource`.
    observation : str
        A registered observation name: ``local`` (default), ``global``, ``g2rl``, ...
    reward : str or callable
        A registered reward name, ``sparse`` (default), ``g2rl``, ``naive``, ..., or
        ``fn(ctx, agents) -> rewards``.
    observation_options, reward_options : dict, optional
        Keyword arguments of the encoder and reward factories (``{"radius": 7}`` for
        ``local``).
    render_mode : {None, "rgb_array"}
    render_cell : int
        Pixels per cell of rendered frames.

    Raises
    ------
    ValueError
        Naming the suite, scenario, name or option at fault.
    """

    def __init__(
        self,
        source: str | Path | Suite | Problem,
        scenario: str | None = None,
        *,
        observation: str = "local",
        reward: RewardSpec = "sparse",
        observation_options: dict[str, Any] | None = None,
        reward_options: dict[str, Any] | None = None,
        render_mode: str | None = None,
        render_cell: int = RENDER_CELL_PX,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if isinstance(render_cell, bool) or not isinstance(render_cell, int) or render_cell < 1:
            raise ValueError(f"render_cell must be a positive int, got {render_cell!r}")
        self.render_mode = render_mode
        self.render_cell = render_cell
        self.source = EpisodeSource(source, scenario)
        self.template = self.source.instance(0)
        self.encoder = observation_encoder(observation, self.template, observation_options or {})
        self.reward = reward_function(reward, self.template, reward_options or {})
        self.ctx: EnvContext | None = None
        self._shortest: np.ndarray | None = None
        self._metrics_at: tuple[int, dict[str, Any], list[dict[str, Any]]] | None = None
        self._done = np.zeros(0, dtype=bool)

    @property
    def num_agents(self) -> int:
        return self.template.num_agents

    def context(self) -> EnvContext:
        if self.ctx is None:
            raise RuntimeError("call reset() before step()")
        return self.ctx

    def start(self, rng: np.random.Generator, options: dict[str, Any] | None) -> EnvContext:
        """Begin an episode: ``options["instance"]``, or a random instance drawn with ``rng``.

        Other keys of ``options`` are ignored (wrappers and API tests pass their own).
        """
        index = (options or {}).get("instance")
        problem = self.source.random(rng) if index is None else self.source.instance(index)
        if problem.num_agents != self.num_agents:
            raise ValueError(
                f"{problem.name}: {problem.num_agents} agents, the environment has "
                f"{self.num_agents}"
            )
        n = problem.num_agents
        sim = Simulator(problem)
        self.ctx = EnvContext(problem, sim, np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))
        self._shortest = None
        self._metrics_at = None
        self._done = ~sim.active | sim.reached()
        self.encoder.reset(self.ctx)
        self.reward.reset(self.ctx)
        return self.ctx

    def step(self, actions: np.ndarray) -> EnvContext:
        """One joint move; agents already done are given Idle."""
        ctx = self.context()
        sim = ctx.sim
        act = np.where(self._done, IDLE, np.asarray(actions, dtype=np.int64))
        before, reached = sim.collisions, sim.reached()
        sim.step(act)
        ctx.collided = sim.collisions > before
        ctx.arrived = sim.reached() & ~reached & ~self._done
        return ctx

    def terminated(self) -> np.ndarray:
        """Agents that reached their goal or failed (they act no more), shape (n,)."""
        sim = self.context().sim
        return sim.reached() | sim.failed | self._done

    def truncated(self) -> np.ndarray:
        """Agents not terminated when the step limit ``max_steps`` is reached, shape (n,)."""
        ctx = self.context()
        return ~self.terminated() & (ctx.sim.t >= ctx.problem.max_steps)

    def finish_step(self) -> None:
        """Mark the agents whose episode ended in this step as done."""
        self._done = self.terminated() | self.truncated()

    def info(self, agent: int) -> dict[str, Any]:
        """The runner's metrics of ``agent`` so far; with the run's rows once it ends."""
        ctx = self.context()
        info = agent_info(ctx.sim, agent)
        info["instance"] = ctx.problem.name
        if self._done[agent]:
            run, agents = self._metrics()
            info["moving_cost"] = agents[agent]["moving_cost"]
            info["run"] = run
        return info

    def _metrics(self) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The run's and the agents' metrics now, computed once per time step."""
        ctx = self.context()
        if self._metrics_at is None or self._metrics_at[0] != ctx.sim.t:
            p = ctx.problem
            if self._shortest is None:
                self._shortest = four_connected_lengths(p.grid, p.starts, p.goals)
            self._metrics_at = (ctx.sim.t, *episode_metrics(p, ctx.sim, self._shortest))
        return self._metrics_at[1], self._metrics_at[2]

    def render(self) -> np.ndarray | None:
        """The world now as an RGB image, shape (H x cell, W x cell, 3) uint8, in ``rgb_array``
        mode (None otherwise).

        The colours of ``mapfbench render``: free, static, dynamic obstacles, each agent's
        colour and a light square at its goal.
        """
        if self.render_mode != "rgb_array":
            return None
        ctx = self.context()
        sim, problem = ctx.sim, ctx.problem
        h, w = problem.grid.shape
        cell = self.render_cell
        img = np.empty((h, w, 3), dtype=np.uint8)
        img[:] = canvas.rgb(canvas.FREE)
        img[problem.grid.blocked] = canvas.rgb(canvas.STATIC)
        cells = sim.dynamic_cells
        img.reshape(-1, 3)[cells] = canvas.rgb(canvas.DYNAMIC)
        in_world = sim.in_world
        for a, goal in enumerate(problem.goals):
            img[goal[0], goal[1]] = canvas.light(canvas.agent_color(a))
        for a, pos in enumerate(sim.positions):  # agents over every goal
            if in_world[a]:
                img[pos[0], pos[1]] = canvas.rgb(canvas.agent_color(a))
        return np.repeat(np.repeat(img, cell, axis=0), cell, axis=1)
