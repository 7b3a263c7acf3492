"""The compiled search core against the Python reference: identical paths, bounds and counters."""

from __future__ import annotations

import contextlib
import importlib.util
import itertools
import os
import shutil
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from baselines import native
from baselines.conflicts import ConflictTable
from baselines.constraints import Constraints
from baselines.distances import distance_maps
from baselines.env import Env
from baselines.spacetime import FOCAL_BUDGET, Counters, plan_path
from mapfbench.grid import Grid
from mapfbench.problem import AtGoal, Problem

_core = native.load("auto")
"""The compiled core if it is built (whatever ``MAPFBENCH_CORE`` says), else None."""

needs_core = pytest.mark.skipif(_core is None, reason="baselines._core is not built")

CASES = 400
"""Random instances compared per run of the equivalence test."""


@pytest.fixture
def compiled(monkeypatch):
    """The compiled core in use, whatever ``MAPFBENCH_CORE`` says (the tables built inside
    the test mirror their counts for it)."""
    monkeypatch.setattr(native, "CORE", _core)


def _random_env(rng: np.random.Generator, many: bool) -> Env:
    """A random grid with random agents (``many``: more than 64, for wide agent masks)."""
    if many:
        rows, cols, density, n = 10, 10, 0.1, int(rng.integers(65, 80))
    else:
        rows, cols = int(rng.integers(3, 9)), int(rng.integers(3, 9))
        density, n = float(rng.uniform(0.0, 0.3)), int(rng.integers(1, 6))
    blocked = rng.random((rows, cols)) < density
    free = np.argwhere(~blocked)
    if len(free) < n + 1:
        blocked[:] = False
        free = np.argwhere(~blocked)
    starts = free[rng.choice(len(free), size=n, replace=False)]
    goals = free[rng.choice(len(free), size=n, replace=False)]
    at_goal: AtGoal = "stay" if rng.random() < 0.6 else "disappear"
    max_steps = int(rng.integers(8, 40))
    return Env(Problem(Grid(blocked), starts, goals, max_steps, at_goal=at_goal, seed=0))


def _random_walk(rng: np.random.Generator, env: Env, length: int) -> tuple[int, ...]:
    free = [c for c in range(env.cells) if len(env.moves[c]) > 1 or env.h[0][c] >= 0]
    cell = int(rng.choice(free))
    path = [cell]
    for _ in range(length):
        cell = int(rng.choice(env.moves[cell]))
        path.append(cell)
    return tuple(path)


def _random_constraints(rng: np.random.Generator, env: Env) -> Constraints:
    N = env.cells
    cons = Constraints(env.goals[0], N)
    for _ in range(int(rng.integers(0, 12))):
        t = int(rng.integers(0, 14))
        cell = int(rng.integers(0, N))
        if rng.random() < 0.3:
            cell = env.goals[0]
        if rng.random() < 0.6:
            cons = cons.with_vertex(N, cell, t)
        elif len(env.moves[cell]) > 1:
            v = int(rng.choice(env.moves[cell][:-1]))
            cons = cons.with_edge(N, cell, v, max(t, 1))
    if rng.random() < 0.2:
        cons = cons.with_rest(int(rng.integers(0, N)), int(rng.integers(0, 10)))
    if rng.random() < 0.15:
        cons = cons.with_max_len(int(rng.integers(2, 20)))
    return cons


def _random_table(rng: np.random.Generator, env: Env) -> ConflictTable | None:
    if rng.random() < 0.15:
        return None
    cat = ConflictTable(env)
    others = range(1, env.n)
    for i in others:
        if rng.random() < 0.8:
            cat.add(i, _random_walk(rng, env, int(rng.integers(0, 16))))
    for i in others:  # replaced and removed paths must leave the mirror as the dicts
        if rng.random() < 0.3:
            cat.set(i, _random_walk(rng, env, int(rng.integers(0, 16))))
        elif rng.random() < 0.1:
            cat.remove(i)
    return cat


def on_both_cores(run: Callable[[], Any]) -> tuple[Any, Any]:
    """``run()`` on the compiled core, then on the Python reference."""
    out = []
    for reference in (False, True):
        with native.python_reference() if reference else contextlib.nullcontext():
            out.append(run())
    return out[0], out[1]


def _both(env, cons, **kwargs):
    """``plan_path`` on the compiled core and on the Python reference, with their counters."""

    def run() -> tuple[object, int, int]:
        counters = Counters()
        try:
            result: object = plan_path(env, 0, cons, counters=counters, **kwargs)
        except TimeoutError:
            result = "timeout"
        return result, counters.ll_expanded, counters.ll_searches

    return on_both_cores(run)


@needs_core
def test_compiled_distance_maps_equal_the_grids(compiled):
    rng = np.random.default_rng(20261218)
    for _ in range(300):
        rows, cols = (int(x) for x in rng.integers(1, 13, 2))
        blocked = rng.random((rows, cols)) < rng.uniform(0.0, 0.6)  # often several components
        grid = Grid(blocked)
        free = np.argwhere(~blocked)
        if not len(free):
            continue
        sources = free[rng.choice(len(free), size=min(len(free), 4), replace=False)]
        found = distance_maps(grid, sources)
        assert found.dtype == np.int64
        assert np.array_equal(found, grid.distance_maps(sources).reshape(len(sources), -1))
    with pytest.raises(ValueError, match="not a free cell"):
        distance_maps(Grid(np.array([[True, False]])), np.array([[0, 0]]))


@needs_core
def test_compiled_search_equals_the_python_reference_on_random_instances(compiled):
    rng = np.random.default_rng(20261217)
    found = focal_cases = 0
    for case in range(CASES):
        env = _random_env(rng, many=case % 25 == 0)
        cons = _random_constraints(rng, env)
        cat = _random_table(rng, env)
        kwargs: dict[str, Any] = {"cat": cat, "w": float(rng.choice([1.0, 1.1, 1.5]))}
        if rng.random() < 0.3:
            kwargs["flex"] = int(rng.integers(0, 20))
        if rng.random() < 0.3:
            kwargs["lower"] = int(rng.integers(0, 15))
        if rng.random() < 0.2:
            kwargs["start"] = _random_walk(rng, env, 0)[0]
            kwargs["t0"] = int(rng.integers(0, 6))
        if rng.random() < 0.2:
            kwargs["t_end"] = int(kwargs.get("t0", 0)) + int(rng.integers(1, 8))
        compiled, python = _both(env, cons, **kwargs)
        assert compiled == python, f"case {case}: {kwargs}"
        if isinstance(python[0], tuple):
            found += 1
            path = python[0][0]
            assert all(b in env.moves[a] for a, b in itertools.pairwise(path))
        focal_cases += kwargs["w"] != 1.0
    assert found > CASES // 3 and focal_cases > CASES // 3  # the cases exercise both


@needs_core
def test_compiled_search_equals_the_reference_past_the_focal_budget(compiled):
    # a wall of waiting agents across the grid: every way to the goal meets one of them, so
    # the focal order exhausts the conflict-free states, switches to deepest-first after
    # FOCAL_BUDGET expansions, in both implementations at the same node
    wall = [(r, 8) for r in range(16)]
    env = Env(Problem(Grid(np.zeros((16, 16), dtype=bool)), np.array([(0, 0), *wall]),
                      np.array([(15, 15), *wall]), 80, at_goal="stay", seed=0))  # fmt: skip
    cat = ConflictTable(env)
    for i, (r, c) in enumerate(wall, 1):
        cat.add(i, (r * 16 + c,) * 60)
    cons = Constraints(env.goals[0], env.cells)
    for w, flex in ((1.5, 0), (1.1, 40)):
        compiled, python = _both(env, cons, cat=cat, w=w, flex=flex)
        assert compiled == python
        assert python[1] > FOCAL_BUDGET


@needs_core
def test_both_implementations_pass_a_deadline_at_the_same_expansion(compiled):
    blocked = np.zeros((30, 30), dtype=bool)
    blocked[1:, 15] = True  # the goal sits behind a wall whose gap is closed for a long time
    env = Env(Problem(Grid(blocked), np.array([[29, 0]]), np.array([[29, 29]]), 400, seed=0))
    cons = Constraints(env.goals[0], env.cells)
    for t in range(1, 300):
        cons = cons.with_vertex(env.cells, 15, t)
    compiled, python = _both(env, cons, deadline=time.perf_counter() - 1.0)
    assert compiled == python
    assert python[0] == "timeout" and python[1] == 1024


def test_the_switch_reads_its_three_modes():
    assert native.load("python") is None
    with pytest.raises(ValueError, match="MAPFBENCH_CORE='fast'"):
        native.load("fast")
    if _core is None:
        with pytest.raises(ImportError, match="not built"):
            native.load("compiled")
    else:
        assert native.load("compiled") is _core
        assert native.load("auto") is _core


def test_the_python_fallback_is_said_once(monkeypatch):
    monkeypatch.setattr(native, "CORE", None)
    monkeypatch.setattr(native, "_warned", False)
    monkeypatch.delenv("MAPFBENCH_CORE", raising=False)
    with pytest.warns(RuntimeWarning, match="not built"):
        assert native.core() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert native.core() is None


def test_the_core_is_built_where_a_compiler_is():
    if os.environ.get("MAPFBENCH_CORE") == "python" or not (
        shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")
    ):
        pytest.skip("no C++ compiler here, so no compiled core is expected")
    assert _core is not None, "a C++ compiler is present but baselines._core was not built"


def _references_module() -> Any:
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "references.py"
    spec = importlib.util.spec_from_file_location("benchmarks_references", script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


FAKE_REFERENCE = """#!{python}
import sys
args = sys.argv[1:]
out = args[args.index("-o") + 1]
with open(out, "w") as fh:
    fh.write("runtime,solution cost,solver name\\n0.01,{cost},fake\\n")
"""


@pytest.mark.parametrize(("cost", "equal", "code"), [(72, "yes", 0), (71, "no", 1)])
def test_the_reference_benchmark_reads_the_reference_and_gates_optimal_costs(
    tmp_path, capsys, cost, equal, code
):
    # a stand-in for CBSH2-RTC that reports a sum of costs; ours is 72 on this instance
    fake = tmp_path / "cbs"
    fake.write_text(FAKE_REFERENCE.format(python=sys.executable, cost=cost))
    fake.chmod(0o755)
    references = _references_module()
    argv = ["--cbsh2rtc", str(fake), "--instances", "empty-16-16:6", "--solvers", "cbs"]
    assert references.main(argv) == code
    row = capsys.readouterr().out.splitlines()[-1].split()
    assert row[-3:] == ["72", str(cost), equal], row
