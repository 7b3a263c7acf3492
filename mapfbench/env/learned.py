"""Learned policies as solvers: a callable ``observations -> actions`` on a named encoder."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any, ClassVar, cast

import numpy as np

from mapfbench.actions import IDLE
from mapfbench.env.context import EnvContext
from mapfbench.env.registry import EncoderFactory, _lookup, observation_encoder, observations
from mapfbench.errors import VisibilityError
from mapfbench.observation import Observability, Observation
from mapfbench.problem import Problem
from mapfbench.sim import Simulator
from mapfbench.solvers import Policy

__all__ = ["LearnedPolicy", "ObservedWorld", "learned_policy", "live_agents"]

ActFn = Callable[[list[Any]], Any]
"""``fn(observations) -> actions``: one observation per live agent in, one action each out."""


def live_agents(obs: Observation) -> np.ndarray:
    """Agents an environment still steps: in the world and not on their goal, indices (k,).

    The environments end a robot's episode when it reaches its goal (or fails); from then
    on it waits. A learned policy encodes and moves exactly these agents.
    """
    at_goal = (obs.positions == obs.goals).all(axis=1)
    return np.flatnonzero(obs.active & ~at_goal)


class ObservedWorld:
    """What observation encoders read of ``ctx.sim``, built from a policy's :class:`Observation`.

    The same attributes as the runner's :class:`~mapfbench.sim.Simulator` for the state a
    policy may see (``t``, ``positions``, ``in_world``, ``active``, ``entity_map``,
    ``dynamic_cells``, ``observe``), so an encoder run in :class:`LearnedPolicy` takes the
    code path it takes in the environments. A local policy's world refuses global reads
    with a :class:`~mapfbench.errors.VisibilityError`.
    """

    def __init__(self, problem: Problem, obs: Observation) -> None:
        self.problem = problem
        self.obs = obs
        self.t = obs.t

    @property
    def positions(self) -> np.ndarray:
        return self.obs.positions.copy()

    @property
    def in_world(self) -> np.ndarray:
        return self.obs.active.copy()

    @property
    def active(self) -> np.ndarray:
        return self.obs.active.copy()

    @property
    def entity_map(self) -> np.ndarray:
        return self.obs.entity_map().copy()

    @property
    def dynamic_cells(self) -> np.ndarray:
        flat = self.obs.entity_map().reshape(-1)
        cells = np.flatnonzero(flat >= self.obs.num_agents)
        return cells[np.argsort(flat[cells], kind="stable")]

    def observe(self, observability: Observability = "global", radius: int | None = None) -> Any:
        """The observation given to the policy, or a narrower view of a global one."""
        obs = self.obs
        if observability == obs.observability and radius == obs.radius:
            return obs
        if obs.observability != "global":
            want = f"local view of radius {radius}" if observability == "local" else "global view"
            raise VisibilityError(
                f"the encoder reads a {want}; this policy sees a local view of radius {obs.radius}"
            )
        return Observation(
            obs.t,
            obs.grid,
            obs.positions.copy(),
            obs.goals,
            obs.active.copy(),
            obs.entity_map().copy(),
            observability,
            radius,
        )

    def __getattr__(self, name: str) -> Any:
        raise AttributeError(
            f"a learned policy's world has no {name!r}: encoders may read t, positions, "
            "in_world, active, entity_map, dynamic_cells and observe()"
        )


def _factory(observation: str, options: Mapping[str, Any]) -> EncoderFactory:
    """The registered factory of ``observation``, its options checked against its signature."""
    factory: EncoderFactory = _lookup("observation", observations(), observation)
    try:
        inspect.signature(factory).bind(None, **options)
    except TypeError as exc:
        raise ValueError(f"observation {observation!r}: {exc}") from None
    return factory


def _view(
    factory: EncoderFactory, options: Mapping[str, Any], view_radius: int | None
) -> tuple[Observability, int | None]:
    """Observability and radius: the encoder's own ``radius`` option, else ``view_radius``."""
    if view_radius is not None:
        if isinstance(view_radius, bool) or not isinstance(view_radius, int) or view_radius < 0:
            raise ValueError(f"view_radius must be an int >= 0, got {view_radius!r}")
        return "local", view_radius
    param = inspect.signature(factory).parameters.get("radius")
    if param is None or param.kind is param.VAR_KEYWORD:
        return "global", None
    radius = options.get("radius", param.default)
    if isinstance(radius, bool) or not isinstance(radius, int) or radius < 0:
        raise ValueError(f"observation option radius must be an int >= 0, got {radius!r}")
    return "local", radius


class LearnedPolicy(Policy):
    """A policy that encodes its observations as the learning environments do and decides.

    Subclasses set :attr:`observation` (a registered encoder name), optionally
    :attr:`observation_options` and :attr:`view_radius`, and implement :meth:`decide`.
    An encoder with a ``radius`` option (``local``) makes a ``local`` policy of that radius;
    ``view_radius`` declares any other encoder local (``g2rl``: ``(fov - 1) // 2``); else
    the policy is ``global``.

    Each step the policy builds the environments' :class:`~mapfbench.env.EnvContext` from
    its observation (:class:`ObservedWorld`), encodes the :func:`live_agents` with the same
    encoder code and gives :meth:`decide` those observations, in agent order; agents on
    their goal wait, as in the environments. ``ctx.collided`` and ``ctx.arrived`` are all
    False (a policy does not see the last step's events; rewards read them, encoders should
    not).

    Raises
    ------
    ValueError
        At class creation, for an unknown observation name or option; in :meth:`act`, when
        :meth:`decide` returns other than one action 0..4 per observation.
    """

    observation: ClassVar[str] = "local"
    observation_options: ClassVar[Mapping[str, Any]] = {}
    view_radius: ClassVar[int | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        factory = _factory(cls.observation, cls.observation_options)
        cls.observability, cls.radius = _view(factory, cls.observation_options, cls.view_radius)

    def decide(self, observations: list[Any]) -> Any:
        """Actions (0 Up, 1 Down, 2 Left, 3 Right, 4 Idle), one per observation, in order."""
        raise NotImplementedError

    def reset(self, problem: Problem) -> None:
        self.problem = problem
        self.encoder = observation_encoder(
            self.observation, problem, dict(self.observation_options)
        )
        self.ctx: EnvContext | None = None

    def context(self, obs: Observation) -> EnvContext:
        """The episode's context with the world of ``obs`` (the encoder is reset at t=0)."""
        world = cast(Simulator, ObservedWorld(self.problem, obs))
        if self.ctx is None:
            n = self.problem.num_agents
            self.ctx = EnvContext(self.problem, world, np.zeros(n, bool), np.zeros(n, bool))
            self.encoder.reset(self.ctx)
        else:
            self.ctx.sim = world
        return self.ctx

    def act(self, obs: Observation) -> np.ndarray:
        ctx = self.context(obs)
        agents = live_agents(obs)
        out = np.full(obs.num_agents, IDLE, dtype=np.int64)
        if len(agents) == 0:
            return out
        chosen = np.asarray(self.decide(self.encoder.encode(ctx, agents)))
        if (
            chosen.shape != agents.shape
            or not np.issubdtype(chosen.dtype, np.integer)
            or ((chosen < 0) | (chosen > IDLE)).any()
        ):
            raise ValueError(
                f"{type(self).__name__}: decide() gave {chosen.dtype} {chosen.shape}, "
                f"expected {len(agents)} actions in 0..{IDLE} (one per observation)"
            )
        out[agents] = chosen
        return out


def learned_policy(
    act: ActFn,
    observation: str = "local",
    *,
    name: str | None = None,
    view_radius: int | None = None,
    **encoder_options: Any,
) -> type[LearnedPolicy]:
    """A :class:`LearnedPolicy` class deciding with ``act`` on the ``observation`` encoder.

    Parameters
    ----------
    act : callable
        ``act(observations) -> actions``: a list of the live agents' observations, exactly
        as the environments give them, to a sequence of actions 0..4, one per observation.
    observation : str
        A registered observation name (``local``, ``global``, ``g2rl``, ...).
    name : str, optional
        The class name (default: from ``act``'s name).
    view_radius : int, optional
        Declare the policy ``local`` with this radius (for encoders without a ``radius``
        option).
    **encoder_options
        Options of the encoder (``radius=3`` for ``local``).

    Returns
    -------
    type[LearnedPolicy]
        Register it: ``register("my-agent")(learned_policy(fn, observation="g2rl"))``.

    Examples
    --------
    >>> from mapfbench.solvers import register
    >>> Agent = register("always-idle")(learned_policy(lambda obs: [4] * len(obs), radius=2))
    >>> Agent.observability, Agent.radius
    ('local', 2)
    """
    label = getattr(act, "__name__", type(act).__name__)
    cls_name = name or "".join(p.capitalize() for p in label.strip("_<>").split("_")) + "Policy"

    def decide(self: LearnedPolicy, observations: list[Any]) -> Any:
        return act(observations)

    namespace = {
        "__doc__": f"A learned policy: {label} on the {observation!r} observation.",
        "__module__": getattr(act, "__module__", __name__),
        "observation": observation,
        "observation_options": dict(encoder_options),
        "view_radius": view_radius,
        "decide": decide,
    }
    return cast(type[LearnedPolicy], type(cls_name, (LearnedPolicy,), namespace))
