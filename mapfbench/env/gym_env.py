"""A ``gymnasium.Env`` of one robot in a one-robot scenario, stepped in the runner's simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from mapfbench.actions import Action
from mapfbench.env.core import EnvCore
from mapfbench.problem import Problem
from mapfbench.scenario import Suite, load_suite

__all__ = ["ENV_ID", "MapfEnv", "register_envs", "register_suite"]

ENV_ID = "mapfbench/Single-v0"
"""The gymnasium id of :class:`MapfEnv` (``gymnasium.make(ENV_ID, source=..., scenario=...)``)."""


class MapfEnv(gymnasium.Env[Any, np.int64]):
    """One robot of a one-robot scenario (or problem) as a gymnasium environment.

    Parameters
    ----------
    source : str, Path, Suite or Problem
        A suite file with ``scenario``, or a one-agent :class:`Problem`.
    scenario : str, optional
        The scenario's name (optional for a one-scenario suite).
    **options
        ``observation``, ``reward``, ``observation_options``, ``reward_options``,
        ``render_mode`` and ``render_cell``, as for :class:`mapfbench.env.core.EnvCore`.

    Notes
    -----
    ``reset(options={"instance": i})`` is the runner's instance ``i``; without it, a random
    instance from ``self.np_random``. ``terminated`` at the goal (or on failing with
    ``collision = "fail"``), ``truncated`` at ``max_steps``. ``info``: ``t``,
    ``collisions``, ``reached``, ``failed``, ``arrival_step``, ``instance``; at the end also
    ``moving_cost`` and ``run`` (the run's metrics as ``runs.parquet`` has them).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012 - gymnasium's

    def __init__(
        self, source: str | Path | Suite | Problem, scenario: str | None = None, **options: Any
    ) -> None:
        self.core = EnvCore(source, scenario, **options)
        if self.core.num_agents != 1:
            raise ValueError(
                f"{self.core.source.label}: {self.core.num_agents} agents; MapfEnv is for one "
                "robot (use make_parallel_env)"
            )
        self.observation_space = self.core.encoder.space()
        self.action_space = spaces.Discrete(len(Action))
        self.render_mode = self.core.render_mode
        self._agents = np.zeros(1, dtype=np.int64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        ctx = self.core.start(self.np_random, options)
        obs = self.core.encoder.encode(ctx, self._agents)[0]
        return obs, self.core.info(0)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if not self.action_space.contains(action):
            raise ValueError(f"action must be one of 0..{len(Action) - 1}, got {action!r}")
        ctx = self.core.step(np.array([int(action)]))
        reward = float(self.core.reward(ctx, self._agents)[0])
        terminated = bool(self.core.terminated()[0])
        truncated = bool(self.core.truncated()[0])
        self.core.finish_step()
        obs = self.core.encoder.encode(ctx, self._agents)[0]
        return obs, reward, terminated, truncated, self.core.info(0)

    def render(self) -> np.ndarray | None:
        return self.core.render()


def register_envs() -> None:
    """Register :data:`ENV_ID` with gymnasium (done when this module is imported)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point=f"{__name__}:MapfEnv")


def register_suite(path: str | Path, namespace: str = "mapfbench") -> list[str]:
    """Register every one-robot scenario of a suite file as a gymnasium id.

    The id of scenario ``S`` of suite ``N`` is ``namespace/N-S-v0``; ``gymnasium.make``
    of it is :class:`MapfEnv` of that scenario (other keywords pass through).

    Returns
    -------
    list of str
        The ids, in the suite's order.

    Raises
    ------
    SuiteError
        Naming the file and line, if the suite is invalid.
    """
    suite = load_suite(path)
    ids = []
    for sc in suite.scenarios:
        if sc.agents.count != 1:
            continue
        env_id = f"{namespace}/{suite.name}-{sc.name}-v0"
        kwargs = {"source": str(Path(path).resolve()), "scenario": sc.name}
        gymnasium.register(env_id, entry_point=f"{__name__}:MapfEnv", kwargs=kwargs)
        ids.append(env_id)
    return ids


register_envs()
