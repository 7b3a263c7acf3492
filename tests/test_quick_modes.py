"""Every script in benchmarks/ and scripts/ runs end to end in its ``--quick`` mode (as CI runs it).

Each runs as ``python SCRIPT --quick`` in a subprocess and must exit 0 and print its figure;
a change that breaks a script makes its test red. Also the benchmark's peer figure: POGEMA
measured in the same run when it imports, no ratio when it does not (never a constant).
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]

QUICK: dict[str, str] = {
    "benchmarks/env_throughput.py": (
        r"ours make_vector_env, 1 world +[\d,.]+ .*\npeer: .*\nencoder cost per agent-step "
        r".*local r7 \d+\.\d+ us, g2rl fov 15 \d+\.\d+ us"
    ),
    "benchmarks/g2rl_speed.py": r"projected 200,000-step run .*: \d+\.\d+ h",
    "benchmarks/orca_step.py": r"free-128 +\d+\.\d{3} +\d+\.\d{3}",
    "benchmarks/planners.py": r"\n +10 hca +1/1 .*\ntargets ",
    "benchmarks/references.py": r"empty-16-16-random-1 k=6 +cbs +\d+\.\d{3} +- +- +72 +- +-",
    "benchmarks/shortest_paths.py": r"networkx\.astar_path .*results agree with networkx: True",
    "benchmarks/sim_throughput.py": r"\(b\) 40x40, 64 agents +64 +[\d,]+ .*\npeer: POGEMA",
    "scripts/ablations.py": (
        r"models 7, 13, 15 are copies of g2rl\.pt.*"
        r"\| group \| FOV \| moving cost: ours \(std\) \| paper \| ours - paper \|.*"
        r"\| Random-50 \| 7 \| \d+\.\d\d \(\d+\.\d\d\) \| 1\.49 \|.*"
        r"\| 15 - 13 \| \*\*all\*\* \| 1 \| [-+]\d\.\d{3} \[.*"
        r'- "changes little from 13 to 15" \(paper\): \*\*(holds|does not hold|cannot tell)\*\*'
    ),
    "scripts/calibrate_world.py": (
        r"\| random-winner/replan/auto \| \d+\.\d{3} \[\d+\.\d{3}, \d+\.\d{3}\] \(6 cells\)"
    ),
    "scripts/collision_runs.py": r"\| global-replanning \| random-dynamic \| \d+ \|",
    "scripts/g2rl_greedy_diagnosis.py": r"ends: \{'[a-z]+': \d+",
    "scripts/near_goal_actions.py": r"d1_chose_closer.*g2rl\.pt +\d+",
    "scripts/obstacle_ties.py": r"RunSummary\(total=1, skipped=0, ran=1, errors=0",
    "scripts/paper_tables.py": r"\| Regular-50 \| global-replanning \| \d+\.\d\d \(",
    "scripts/stalled_robots.py": r"stalled +pushing +moving.*global-replanning +random-dynamic",
    "scripts/train_ablation.py": (
        r"fov15: new at step 0 of 200.*fov15: warm at step 200 of 300.*"
        r"fov15: stopped at step 300 of 300.*budget reached; exported.*copied it to .*nt4\.pt"
    ),
    "scripts/time_budget.py": r"chosen waits of the robots that did not arrive:\n +random g2rl",
    "scripts/validate_checkpoints.py": r"random-dynamic +successes.*g2rl\.pt,symmetries=1 +\d",
}
"""Each script and what its quick mode must print (a regular expression, ``.`` any character)."""


def test_every_script_has_a_quick_test() -> None:
    found = {
        str(p.relative_to(ROOT))
        for folder in ("benchmarks", "scripts")
        for p in (ROOT / folder).glob("*.py")
        if not p.name.startswith("_")  # scripts/_quick.py: their shared tiny inputs
    }
    assert found == set(QUICK), "a script without a --quick test in QUICK"


def _run(script: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_WAIT_POLICY": "PASSIVE"}
    return subprocess.run(
        [sys.executable, script, "--quick"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )


@pytest.fixture(scope="module")
def quick_runs(request: pytest.FixtureRequest) -> Iterator[dict[str, Future[Any]]]:
    """The selected scripts' quick runs, two at a time (one per core of a 2-core runner)."""
    params = [
        getattr(getattr(item, "callspec", None), "params", {})
        for item in request.session.items
        if getattr(item, "module", None) is request.module
    ]
    selected = [p["script"] for p in params if "script" in p]
    with ThreadPoolExecutor(max_workers=2) as pool:
        yield {script: pool.submit(_run, script) for script in selected}


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(QUICK))
def test_quick_mode_runs_and_prints_its_figure(
    script: str, quick_runs: dict[str, Future[Any]]
) -> None:
    done = quick_runs[script].result()
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    assert re.search(QUICK[script], done.stdout, re.DOTALL), done.stdout[-3000:]


def _load(path: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(Path(path).stem, ROOT / path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _FakeEnv:
    """POGEMA's interface: ``step`` returns (obs, rewards, terminated, truncated, infos)."""

    def __init__(self, agents: int) -> None:
        self.agents = agents
        self.steps = 0

    def reset(self, seed: int | None = None) -> tuple[list[Any], dict[str, Any]]:
        return [None] * self.agents, {}

    def step(self, actions: list[int]) -> tuple[Any, ...]:
        assert len(actions) == self.agents
        self.steps += 1
        never = [False] * self.agents
        return [None] * self.agents, [0.0] * self.agents, never, never, [{}] * self.agents


def _fake_pogema(configs: list[dict[str, Any]]) -> ModuleType:
    fake = ModuleType("pogema")
    fake.__version__ = "0.0-test"  # type: ignore[attr-defined]

    def grid_config(**kwargs: Any) -> SimpleNamespace:
        configs.append(kwargs)
        return SimpleNamespace(**kwargs)

    fake.GridConfig = grid_config  # type: ignore[attr-defined]
    fake.pogema_v0 = lambda grid_config: _FakeEnv(grid_config.num_agents)  # type: ignore[attr-defined]
    return fake


def test_the_peer_is_measured_at_case_b_sizes_and_the_ratio_is_ours_over_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    bench = _load("benchmarks/sim_throughput.py")
    configs: list[dict[str, Any]] = []
    monkeypatch.setattr(bench, "load_pogema", lambda: (_fake_pogema(configs), "POGEMA test"))
    monkeypatch.setattr(bench, "measure_pogema", _spy(bench.measure_pogema, 1000.0))
    monkeypatch.setattr(bench, "measure", lambda problem, steps, observe, seed: (0.16, 64))
    problem = bench.random_problem(40, 64, 0.0, 2, 10)
    line = bench.peer_line(problem, steps=10, rounds=2)
    assert (
        configs
        == [
            {
                "num_agents": 64,
                "size": 40,
                "density": 0.15,
                "obs_radius": 7,  # 15x15 observations, as our local windows
                "on_target": "nothing",  # agents stay, as at_goal = "stay"
                "max_episode_steps": 10,
                "seed": 7,
            }
        ]
        * 2
    )
    # ours: 64 agents x 10 steps in 0.16 s = 4,000 agent-steps/s, 4x POGEMA's 1,000
    assert "1,000 agent-steps/s" in line and "4,000" in line and "ratio 4.0x" in line


def _spy(measure: Any, rate: float) -> Any:
    """``measure`` run for real (it must accept the fake), its rate replaced by ``rate``."""

    def run(pogema: ModuleType, steps: int, seed: int) -> float:
        assert measure(pogema, steps, seed) > 0
        return rate

    return run


def test_without_pogema_there_is_no_ratio(monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _load("benchmarks/sim_throughput.py")
    monkeypatch.setitem(sys.modules, "pogema", None)  # import pogema raises ImportError
    module, why = bench.load_pogema()
    assert module is None and "not installed" in why
    line = bench.peer_line(bench.random_problem(40, 64, 0.0, 2, 10), steps=10, rounds=1)
    assert "no ratio" in line and not re.search(r"\d(\.\d)?x", line)
