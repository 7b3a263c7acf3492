"""Learned policies as solvers: the environment's encoder inputs, observability, errors."""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

pytest.importorskip("gymnasium", reason="gymnasium is not installed (extra 'env')")
pytest.importorskip("pettingzoo", reason="pettingzoo is not installed (extra 'env')")

from mapfbench.actions import IDLE
from mapfbench.env import LearnedPolicy, learned_policy, make_parallel_env, observations
from mapfbench.errors import VisibilityError
from mapfbench.generators import free_map
from mapfbench.job import Job, run_job
from mapfbench.problem import Problem
from mapfbench.scenario import load_suite
from mapfbench.sim import Simulator
from mapfbench.solvers import get, parse_spec, register
from tests.mapfbench.tiny_suites import free_scenario, suite_text

STAY = free_scenario("stay", 3, 3, max_steps=40).replace(
    "\n[scenario.map]", '\nat_goal = "stay"\n[scenario.map]'
)
SUITE = suite_text(
    "learned",
    3,
    ["astar"],
    free_scenario("gone", 3, 3, max_steps=40) + "[scenario.dynamic]\ncount = 3\n",
    STAY + "[scenario.dynamic]\ncount = 3\n",
)
"""Three robots on free 6x6 maps with dynamic obstacles, 40 steps; robots at their goal
leave the world (``gone``) or stay (``stay``)."""

CASES = [
    ("local", {"radius": 2}, None),
    ("local", {}, None),
    ("global", {}, None),
    ("g2rl", {"fov": 5}, 2),
]


def _bytes(o: Any) -> bytes:
    if isinstance(o, dict):
        return b"".join(_bytes(o[k]) for k in sorted(o))
    return np.ascontiguousarray(o).tobytes()


def scripted(o: Any) -> int:
    """A deterministic action of an observation (a random walk that depends on what it sees)."""
    return zlib.crc32(_bytes(o)) % 5


class Recorder:
    """The scripted callable: records every batch it is given, acts with :func:`scripted`."""

    def __init__(self) -> None:
        self.batches: list[list[Any]] = []

    def __call__(self, batch: list[Any]) -> list[int]:
        self.batches.append(batch)
        return [scripted(o) for o in batch]


def same(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and np.array_equal(a, b)


def env_batches(
    path: Path, scenario: str, instance: int, observation: str, options: dict[str, Any]
) -> tuple[Problem, list[list[Any]]]:
    """The live agents' observations at each step of the parallel env, scripted actions."""
    env = make_parallel_env(path, scenario, observation=observation, observation_options=options)
    obs, _ = env.reset(options={"instance": instance})
    batches = []
    while env.agents:
        batch = [obs[a] for a in env.agents]
        batches.append(batch)
        actions = {a: scripted(o) for a, o in zip(env.agents, batch, strict=True)}
        obs, *_ = env.step(actions)
    ctx = env.core.context()
    return ctx.problem, batches


def run_policy(problem: Problem, policy: LearnedPolicy) -> Simulator:
    """Step the policy through the runner's simulator as the runner does, to the end."""
    sim = Simulator(problem)
    policy.reset(problem)
    while not sim.done:
        sim.step(policy.act(sim.observe(policy.observability, policy.radius)))
    return sim


@pytest.mark.parametrize("scenario", ["gone", "stay"])
@pytest.mark.parametrize(("observation", "options", "view"), CASES)
def test_policy_sees_exactly_what_the_env_gives(
    tmp_path: Path, scenario: str, observation: str, options: dict[str, Any], view: int | None
) -> None:
    if observation not in observations():
        pytest.skip(f"observation {observation!r} is not registered")
    path = tmp_path / "learned.toml"
    path.write_text(SUITE)
    for instance in range(3):
        problem, expected = env_batches(path, scenario, instance, observation, options)
        recorder = Recorder()
        run_policy(problem, learned_policy(recorder, observation, view_radius=view, **options)())
        got = recorder.batches
        assert len(got) == len(expected) > 1
        for t, (g, e) in enumerate(zip(got, expected, strict=True)):
            assert len(g) == len(e), f"step {t}"
            assert all(same(x, y) for x, y in zip(g, e, strict=True)), f"step {t}"


def test_local_encoder_makes_a_local_policy_of_its_radius() -> None:
    idle = learned_policy(lambda obs: [IDLE] * len(obs), radius=3)
    assert (idle.observability, idle.radius) == ("local", 3)
    default = learned_policy(lambda obs: [IDLE] * len(obs))
    assert (default.observability, default.radius) == ("local", 7)  # the encoder's default
    whole = learned_policy(lambda obs: [IDLE] * len(obs), "global")
    assert (whole.observability, whole.radius) == ("global", None)
    declared = learned_policy(lambda obs: [IDLE] * len(obs), "global", view_radius=2)
    assert (declared.observability, declared.radius) == ("local", 2)


def test_subclass_declares_its_observation() -> None:
    class Greedy(LearnedPolicy):
        """Step along the larger component of the direction to the goal."""

        observation = "local"
        observation_options: ClassVar[Mapping[str, Any]] = {"radius": 1}

        def decide(self, observations: list[Any]) -> list[int]:
            out = []
            for o in observations:
                dr, dc = o["direction"]
                out.append((0 if dr < 0 else 1) if abs(dr) >= abs(dc) else (2 if dc < 0 else 3))
            return out

    assert (Greedy.observability, Greedy.radius) == ("local", 1)
    problem = Problem(free_map(3, 5), np.array([[1, 0]]), np.array([[1, 4]]), max_steps=10)
    sim = run_policy(problem, Greedy())
    assert sim.reached().all() and sim.t == 4


def test_registered_learned_policy_runs_in_the_runner(tmp_path: Path) -> None:
    register("test-learned-idle")(learned_policy(lambda obs: [IDLE] * len(obs), radius=2))
    info = get("test-learned-idle")
    assert info.kind == "policy" and info.observability == "local"
    path = tmp_path / "learned.toml"
    path.write_text(SUITE)
    suite = load_suite(path)
    scenario = suite.scenarios[1]
    result = run_job(Job(suite, scenario, 0, parse_spec("test-learned-idle"), time_limit=20.0))
    assert result.run["status"] == "ok", result.run["message"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("locl",), "unknown observation 'locl'; did you mean local"),
        (("local",), "observation 'local': got an unexpected keyword argument 'radus'"),
        (("local",), "radius must be an int >= 0, got -1"),
        (("global",), "view_radius must be an int >= 0, got True"),
    ],
)
def test_bad_declarations_fail_at_creation_in_one_line(args: tuple[str], message: str) -> None:
    kwargs: dict[str, Any] = {}
    if "radus" in message:
        kwargs = {"radus": 3}
    elif "-1" in message:
        kwargs = {"radius": -1}
    elif "view_radius" in message:
        kwargs = {"view_radius": True}
    with pytest.raises(ValueError) as err:
        learned_policy(lambda obs: [IDLE] * len(obs), *args, **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


def one_robot() -> Problem:
    return Problem(free_map(3, 4), np.array([[1, 0]]), np.array([[1, 2]]), max_steps=5)


@pytest.mark.parametrize("bad", [[], [1, 2], [5], [-1], [1.0], ["up"]])
def test_wrong_actions_are_one_line_errors(bad: list[Any]) -> None:
    policy = learned_policy(lambda obs: bad, radius=1)()
    problem = one_robot()
    policy.reset(problem)
    with pytest.raises(ValueError, match=r"decide\(\) gave .* expected 1 actions in 0..4") as err:
        policy.act(Simulator(problem).observe("local", 1))
    assert "\n" not in str(err.value)


def test_local_policy_cannot_read_global_state() -> None:
    policy = learned_policy(lambda obs: [IDLE] * len(obs), "global", view_radius=1)()
    problem = one_robot()
    policy.reset(problem)
    with pytest.raises(VisibilityError, match="entity_map"):
        policy.act(Simulator(problem).observe("local", 1))


def test_agents_on_their_goal_wait_and_are_not_encoded() -> None:
    recorder = Recorder()
    problem = Problem(
        free_map(3, 4), np.array([[1, 0], [0, 3]]), np.array([[1, 2], [0, 3]]), max_steps=5
    )
    policy = learned_policy(recorder, radius=1)()
    policy.reset(problem)
    actions = policy.act(Simulator(problem).observe("local", 1))
    assert actions[1] == IDLE and len(recorder.batches[0]) == 1
