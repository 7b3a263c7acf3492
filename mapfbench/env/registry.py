"""Observation encoders and rewards of the learning environments, registered by name."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from functools import cache
from importlib.metadata import entry_points
from typing import Any, Protocol

import numpy as np

from mapfbench.env.context import EnvContext
from mapfbench.names import unknown_name
from mapfbench.problem import Problem

__all__ = [
    "OBSERVATION_GROUP",
    "REWARD_GROUP",
    "Encoder",
    "EncoderFactory",
    "Reward",
    "RewardFactory",
    "observation_encoder",
    "observations",
    "register_observation",
    "register_reward",
    "reward_function",
    "rewards",
]

OBSERVATION_GROUP = "mapfbench.env_observations"
"""Entry-point group of observation encoder factories (``g2rl`` registers its frames)."""
REWARD_GROUP = "mapfbench.env_rewards"
"""Entry-point group of reward factories (``g2rl`` registers equation (1))."""


class Encoder(Protocol):
    """What an observation name makes: a space and one observation per agent."""

    def space(self) -> Any:
        """The ``gymnasium.spaces.Space`` of one agent's observation."""

    def reset(self, ctx: EnvContext) -> None:
        """Start an episode (before the first :meth:`encode`)."""

    def encode(self, ctx: EnvContext, agents: np.ndarray) -> list[Any]:
        """The observations of ``agents`` now, one per agent in the order given."""


class Reward(Protocol):
    """What a reward name makes: the reward of each agent's last step."""

    def reset(self, ctx: EnvContext) -> None:
        """Start an episode."""

    def __call__(self, ctx: EnvContext, agents: np.ndarray) -> np.ndarray:
        """Rewards of ``agents`` for the step just made, float array of shape (k,)."""


EncoderFactory = Callable[..., Encoder]
"""``factory(problem, **options)``: ``problem`` is a template instance (map shape, agents)."""
RewardFactory = Callable[..., Reward]
"""``factory(problem, **options)``."""

_OBSERVATIONS: dict[str, EncoderFactory] = {}
_REWARDS: dict[str, RewardFactory] = {}


def register_observation(name: str) -> Callable[[EncoderFactory], EncoderFactory]:
    """Decorator registering an encoder factory under ``name`` in this process."""

    def deco(factory: EncoderFactory) -> EncoderFactory:
        _OBSERVATIONS[name] = factory
        return factory

    return deco


def register_reward(name: str) -> Callable[[RewardFactory], RewardFactory]:
    """Decorator registering a reward factory under ``name`` in this process."""

    def deco(factory: RewardFactory) -> RewardFactory:
        _REWARDS[name] = factory
        return factory

    return deco


@cache
def _entry_points(group: str) -> dict[str, Callable[..., Any]]:
    found: dict[str, Callable[..., Any]] = {}
    for ep in entry_points(group=group):
        if ep.name in found:
            continue
        try:
            found[ep.name] = ep.load()
        except Exception as exc:  # one broken plugin must not break the others
            warnings.warn(
                f"{group} plugin {ep.name!r} ({ep.value}) failed to load: "
                f"{type(exc).__name__}: {exc}",
                RuntimeWarning,
                stacklevel=2,
            )
    return found


# mapfbench's own encoders and rewards, in a module that needs gymnasium: loaded on first use
_BUILTIN_MODULE = "mapfbench.env.builtin"
_BUILTIN_OBSERVATIONS = {"local": "LocalEncoder", "global": "GlobalEncoder"}
_BUILTIN_REWARDS = {"sparse": "SparseReward"}


def _builtins(names: dict[str, str]) -> dict[str, Callable[..., Any]]:
    module = importlib.import_module(_BUILTIN_MODULE)
    return {name: getattr(module, attr) for name, attr in names.items()}


def observations() -> dict[str, EncoderFactory]:
    """Every observation encoder factory by name, sorted."""
    found = {**_builtins(_BUILTIN_OBSERVATIONS), **_entry_points(OBSERVATION_GROUP)}
    return dict(sorted({**found, **_OBSERVATIONS}.items()))


def rewards() -> dict[str, RewardFactory]:
    """Every reward factory by name, sorted."""
    found = {**_builtins(_BUILTIN_REWARDS), **_entry_points(REWARD_GROUP)}
    return dict(sorted({**found, **_REWARDS}.items()))


def _lookup(what: str, table: dict[str, Any], name: str) -> Any:
    try:
        return table[name]
    except KeyError:
        raise ValueError(unknown_name(what, name, table)) from None


class _CallableReward:
    """A plain function ``fn(ctx, agents) -> rewards`` as a :class:`Reward`."""

    def __init__(self, fn: Callable[[EnvContext, np.ndarray], Any]) -> None:
        self.fn = fn

    def reset(self, ctx: EnvContext) -> None:
        pass

    def __call__(self, ctx: EnvContext, agents: np.ndarray) -> np.ndarray:
        out = np.asarray(self.fn(ctx, agents), dtype=np.float64).reshape(-1)
        if out.shape != agents.shape:
            raise ValueError(f"reward function gave {out.shape[0]} values for {len(agents)} agents")
        return out


def _make(what: str, table: dict[str, Any], name: str, problem: Problem, options: Any) -> Any:
    factory = _lookup(what, table, name)
    try:
        return factory(problem, **options)
    except TypeError as exc:  # an unknown or missing option
        raise ValueError(f"{what} {name!r}: {exc}") from None


def observation_encoder(name: str, problem: Problem, options: dict[str, Any]) -> Encoder:
    """The encoder registered as ``name``, made for ``problem`` with ``options``.

    Raises
    ------
    ValueError
        If no encoder has that name (listing the close ones), or an option is wrong.
    """
    encoder: Encoder = _make("observation", observations(), name, problem, options)
    return encoder


def reward_function(
    reward: str | Callable[[EnvContext, np.ndarray], Any], problem: Problem, options: dict[str, Any]
) -> Reward:
    """The reward registered as ``reward``, or a callable ``fn(ctx, agents)`` wrapped.

    Raises
    ------
    ValueError
        If no reward has that name, or an option is wrong.
    """
    if callable(reward):
        return _CallableReward(reward)
    made: Reward = _make("reward", rewards(), reward, problem, options)
    return made
