"""Rebuild one recorded run step by step: agents, dynamic obstacles and G2RL's guidance.

Guidance hook (for G2RL, paper section "Global Guidance and Reward Function"): a policy that
keeps a remaining guidance per robot can record it for ``mapfbench render`` without runner
support, through its statistics::

    from mapfbench.replay import encode_run_guidance

    class G2RL(Policy):
        def reset(self, problem):
            ...
            self._events = {i: [(0, path)] for i, path in enumerate(guidance)}  # (L, 2) cells

        def act(self, obs):
            ...  # robot i reached guidance cell k of its current path at step obs.t:
            self._events[i].append((obs.t + 1, k + 1))  # the first k + 1 cells are removed
            ...  # a re-planned guidance: self._events[i].append((obs.t, new_path))

        def stats(self):
            return {"guidance": encode_run_guidance(self._events)}

The runner stores it in the ``stat_guidance`` column of ``runs.parquet``; a per-agent
``guidance`` column of ``agents.parquet`` in the same :func:`encode_guidance` format is read
first if a runner ever writes one.
"""

from __future__ import annotations

import itertools
import json
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mapfbench.actions import IDLE, action_of_move
from mapfbench.errors import MapfbenchError
from mapfbench.grid import Grid
from mapfbench.metrics import decode_actions, encode_actions, replay_actions
from mapfbench.results import DYNAMIC_FILE, RUNS_FILE, read_metadata, read_results

__all__ = [
    "GUIDANCE_COLUMN",
    "GUIDANCE_STAT",
    "INTENDED_COLUMN",
    "GuidanceEvent",
    "Replay",
    "ReplayError",
    "decode_guidance",
    "encode_guidance",
    "encode_run_guidance",
    "guidance_at",
    "load_replay",
]

GUIDANCE_COLUMN = "guidance"
"""Optional ``agents.parquet`` column: one agent's remaining guidance over time, as written by
:func:`encode_guidance`."""
GUIDANCE_STAT = "stat_guidance"
"""Optional ``runs.parquet`` column: every agent's guidance of the run, as written by
:func:`encode_run_guidance`. A policy reaches it without runner support by returning
``{"guidance": encode_run_guidance(...)}`` from ``Solver.stats()``."""
INTENDED_COLUMN = "intended"
"""Optional ``agents.parquet`` column: the actions an agent *chose* (run-length letters, like
``actions``); with it a replay is exact even where moves were rolled back."""


class ReplayError(MapfbenchError, ValueError):
    """A run that cannot be replayed (missing, without paths, or not reproducible)."""


# -- guidance encoding ---------------------------------------------------------------------

GuidanceEvent = tuple[int, "np.ndarray | int"]
"""``(t, path)``: from step ``t`` on the remaining guidance is ``path`` (shape (L, 2));
``(t, k)``: at step ``t`` the first ``k`` cells of the current guidance are removed."""

_EVENT = re.compile(r"^(\d+)(?:@(?:(-?\d+),(-?\d+):([udlrw0-9]*))?|\+(\d+))$")


def encode_guidance(events: Sequence[GuidanceEvent]) -> str:
    """One agent's guidance history as a compact string (the hook G2RL records).

    Parameters
    ----------
    events : sequence of (int, array or int)
        In increasing step order. ``(t, path)`` sets the remaining guidance from step ``t``
        to ``path``, an (L, 2) array of 4-adjacent ``(row, col)`` cells (empty clears it);
        ``(t, k)`` removes the first ``k`` cells of the current guidance at step ``t`` (the
        paper's "removed guidance cells", section "Global Guidance and Reward Function").

    Returns
    -------
    str
        Events joined by ``;``: ``T@R,C:ACTIONS`` (the path from ``(R, C)`` in the
        MAPF-Tracker letters of :func:`mapfbench.metrics.encode_actions`), ``T@`` (no
        guidance) or ``T+K``; for example ``"0@3,4:5r2d;7+7"``.

    Raises
    ------
    ValueError
        If steps decrease, a count is negative or a path is not 4-connected.
    """
    out: list[str] = []
    last = -1
    for t, what in events:
        t = int(t)
        if t < last:
            raise ValueError(f"guidance events must be in step order, got {t} after {last}")
        last = t
        if isinstance(what, (int, np.integer)):
            if what < 0:
                raise ValueError(f"step {t}: cannot remove {what} guidance cells")
            out.append(f"{t}+{int(what)}")
            continue
        path = np.asarray(what, dtype=np.int64).reshape(-1, 2)
        if len(path) == 0:
            out.append(f"{t}@")
            continue
        codes = []
        for a, b in itertools.pairwise(path):
            code = action_of_move(int(b[0] - a[0]), int(b[1] - a[1]))
            if code is None or code == IDLE:
                raise ValueError(f"step {t}: guidance jumps from {tuple(a)} to {tuple(b)}")
            codes.append(code)
        out.append(f"{t}@{int(path[0, 0])},{int(path[0, 1])}:{encode_actions(codes)}")
    return ";".join(out)


def decode_guidance(text: str) -> list[GuidanceEvent]:
    """Inverse of :func:`encode_guidance`.

    Raises
    ------
    ValueError
        If ``text`` is not a guidance string.
    """
    events: list[GuidanceEvent] = []
    if not text:
        return events
    for part in text.split(";"):
        m = _EVENT.match(part)
        if m is None:
            raise ValueError(f"not a guidance event: {part!r} in {text[:60]!r}")
        t = int(m.group(1))
        if m.group(5) is not None:
            events.append((t, int(m.group(5))))
        elif m.group(2) is None:
            events.append((t, np.zeros((0, 2), dtype=np.int64)))
        else:
            start = (int(m.group(2)), int(m.group(3)))
            events.append((t, replay_actions(start, decode_actions(m.group(4)))))
    return events


def encode_run_guidance(per_agent: Mapping[int, Sequence[GuidanceEvent]]) -> str:
    """Every agent's guidance of one run as JSON ``{"agent": events}``, for ``stats()``."""
    return json.dumps({str(int(k)): encode_guidance(v) for k, v in sorted(per_agent.items())})


def guidance_at(events: Sequence[GuidanceEvent], t: int) -> np.ndarray:
    """Remaining guidance cells at step ``t``, shape (L, 2) (empty before the first event)."""
    current = np.zeros((0, 2), dtype=np.int64)
    for step, what in events:
        if step > t:
            break
        if isinstance(what, (int, np.integer)):
            current = current[int(what) :]
        else:
            current = np.asarray(what, dtype=np.int64).reshape(-1, 2)
    return current


# -- the replay ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Replay:
    """Everything needed to draw one run at every step ``0..steps``.

    Attributes
    ----------
    positions : numpy.ndarray, shape (steps + 1, n, 2)
        Each agent's cell at each step (its last cell once it stopped).
    present : numpy.ndarray of bool, shape (steps + 1, n)
        Whether to draw the agent: ``disappear`` agents are shown up to their arrival step,
        failed agents up to their failure.
    arrived : numpy.ndarray of bool, shape (steps + 1, n)
        Whether the agent counts as arrived at that step.
    dynamic : numpy.ndarray, shape (steps + 1, m, 2)
        Cells of the dynamic obstacles.
    guidance : list of list of GuidanceEvent, or None
        Per agent, when the solver recorded its guidance (G2RL); see :func:`guidance_at`.
    exact : bool
        The replay is the recorded run (see :func:`load_replay`); False means the dynamic
        obstacles may drift from it after some step, listed in ``notes``.
    """

    scenario: str
    instance: int
    solver: str
    grid: Grid
    starts: np.ndarray
    goals: np.ndarray
    at_goal: str
    max_steps: int
    positions: np.ndarray
    present: np.ndarray
    arrived: np.ndarray
    dynamic: np.ndarray
    guidance: list[list[GuidanceEvent]] | None = None
    source: str = "simulator"
    exact: bool = True
    approximate_from: int | None = None
    """First step whose obstacles may differ from the run (None when exact)."""
    notes: tuple[str, ...] = field(default=())

    @property
    def steps(self) -> int:
        """Number of steps of the run (frames ``0..steps``)."""
        return int(self.positions.shape[0] - 1)

    @property
    def num_agents(self) -> int:
        return int(self.positions.shape[1])

    def guidance_cells(self, t: int) -> list[np.ndarray]:
        """Remaining guidance of every agent at step ``t`` (empty arrays without guidance)."""
        empty = np.zeros((0, 2), dtype=np.int64)
        if self.guidance is None:
            return [empty] * self.num_agents
        return [guidance_at(ev, t) for ev in self.guidance]


def _pick_run(runs: pd.DataFrame, scenario: str, instance: int, solver: str) -> pd.Series:
    import difflib

    if runs.empty:
        raise ReplayError("the results hold no runs")
    for col, value in (("scenario", scenario), ("solver", solver)):
        known = sorted(set(map(str, runs[col])))
        if value not in known:
            close = difflib.get_close_matches(value, known, n=3, cutoff=0.5)
            hint = (
                f"; did you mean {', '.join(close)}?" if close else f" (known: {', '.join(known)})"
            )
            raise ReplayError(f"no runs of {col} {value!r}{hint}")
    sel = runs[
        (runs["scenario"] == scenario) & (runs["solver"] == solver) & (runs["instance"] == instance)
    ]
    if sel.empty:
        have = sorted(
            int(i)
            for i in runs[(runs["scenario"] == scenario) & (runs["solver"] == solver)].instance
        )
        raise ReplayError(f"{scenario} x {solver} has no instance {instance} (instances {have})")
    return sel.iloc[0]


def _load_problem(directory: Path, run: pd.Series, suite_path: Path | None) -> Any:
    from mapfbench.scenario import build_problem, load_suite

    meta = read_metadata(directory / RUNS_FILE) if (directory / RUNS_FILE).exists() else {}
    if suite_path is None:
        recorded = meta.get("suite_file")
        if not recorded:
            raise ReplayError(
                f"{directory}: the results do not name their suite file; pass --suite"
            )
        suite_path = Path(recorded)
        if not suite_path.exists():
            raise ReplayError(
                f"suite file {recorded} (from {directory / RUNS_FILE}) not found from "
                f"{Path.cwd()}; pass --suite"
            )
    seed = meta.get("suite_seed")
    suite = load_suite(suite_path, seed=int(seed) if seed is not None else None)
    notes = []
    if meta.get("suite_sha256") and meta["suite_sha256"] != suite.sha256:
        notes.append(f"{suite_path} changed since the run (sha256 differs); instance checked")
    try:
        spec = suite.scenario(str(run["scenario"]))
    except KeyError as exc:
        raise ReplayError(f"{suite_path}: {exc.args[0]}") from None
    return build_problem(suite, spec, int(run["instance"])), notes


def _agent_paths(agents: pd.DataFrame, steps: int, column: str) -> np.ndarray:
    """Actions of each agent for steps 0..steps-1 (Idle after the recorded string)."""
    n = len(agents)
    out = np.full((n, steps), IDLE, dtype=np.int64)
    for i, text in enumerate(agents[column]):
        acts = decode_actions(str(text))[:steps]
        out[i, : len(acts)] = acts
    return out


def _recorded_dynamic(directory: Path, key: tuple[str, int, str], steps: int) -> np.ndarray | None:
    path = directory / DYNAMIC_FILE
    if not path.exists():
        return None
    dyn = pd.read_parquet(path)
    sel = dyn[
        (dyn["scenario"] == key[0]) & (dyn["instance"] == key[1]) & (dyn["solver"] == key[2])
    ].sort_values("obstacle")
    if sel.empty:
        return None
    out = np.empty((steps + 1, len(sel), 2), dtype=np.int64)
    for j, (r, c, text) in enumerate(zip(sel.start_row, sel.start_col, sel.actions, strict=True)):
        cells = replay_actions((int(r), int(c)), decode_actions(str(text))[:steps])
        out[: len(cells), j] = cells
        out[len(cells) :, j] = cells[-1]
    return out


def _ambiguous_steps(
    dynamic: np.ndarray,
    positions: np.ndarray,
    present: np.ndarray,
    actions: np.ndarray,
    hit: np.ndarray,
) -> list[int]:
    """Steps where replaying *executed* actions may differ from the run.

    A move that was rolled back is recorded as Idle. In the run that move could have
    contested the cell an obstacle entered (both rolled back); replayed as Idle, the
    obstacle gets through. Such a step has an obstacle entering a cell next to an idle
    agent that collided at some point; with no such step the replay is the run.
    """
    out = []
    for t in range(dynamic.shape[0] - 1):
        moved = np.any(dynamic[t + 1] != dynamic[t], axis=1)
        if not moved.any():
            continue
        idle = present[t] & (actions[:, t] == IDLE) & hit
        if not idle.any():
            continue
        entered = dynamic[t + 1][moved]
        who = positions[t][idle]
        dist = np.abs(entered[:, None, :] - who[None, :, :]).sum(axis=2)
        if (dist == 1).any():
            out.append(t)
    return out


def load_replay(
    directory: str | Path,
    scenario: str,
    instance: int,
    solver: str,
    *,
    suite: str | Path | None = None,
) -> Replay:
    """Rebuild one run of a results directory for drawing.

    The instance is rebuilt from the suite named in the results' provenance (or ``suite``)
    with :func:`mapfbench.scenario.build_problem`; the recorded agent actions are stepped
    through :class:`mapfbench.sim.Simulator`, which regenerates the dynamic obstacles
    (deterministic per instance seed). The replay is checked against the recording:

    - agents must follow their recorded paths in the simulator;
    - ``dynamic.parquet`` (``mapfbench run --record-dynamic``), when it holds the run, is
      used as is for the obstacles;
    - otherwise the obstacles are the simulator's. They are the run's unless a move that
      was rolled back contested a cell an obstacle entered: the executed actions record such
      a move as Idle, so replayed, the obstacle gets through. Such steps are detected and
      the replay is marked not ``exact`` from the first of them (``approximate_from``,
      ``notes``). An ``intended`` column (the chosen rather than the executed actions)
      would remove the doubt.

    Agents are always drawn on their recorded paths.

    Raises
    ------
    ReplayError
        If the run is missing, has no recorded paths (for example ``invalid_plan``), its
        suite cannot be found or no longer builds the recorded instance.
    """
    d = Path(directory)
    try:
        runs, agents = read_results(d)
    except FileNotFoundError as exc:
        raise ReplayError(str(exc)) from None
    run = _pick_run(runs, scenario, instance, solver)
    label = f"{scenario}#{instance} x {solver}"
    sel = _run_agents(agents, scenario, instance, solver)
    steps_val = run.get("steps")
    if sel.empty or steps_val is None or pd.isna(steps_val):
        msg = f": {run['message']}" if run.get("message") else ""
        raise ReplayError(f"{label} has no recorded paths (status {run['status']}{msg})")
    steps = int(steps_val)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # plugins that fail to load
        problem, notes = _load_problem(d, run, Path(suite) if suite else None)
    starts = sel[["start_row", "start_col"]].to_numpy(np.int64)
    goals = sel[["goal_row", "goal_col"]].to_numpy(np.int64)
    if not (np.array_equal(starts, problem.starts) and np.array_equal(goals, problem.goals)):
        raise ReplayError(
            f"{label}: the suite now builds another instance (starts or goals differ); "
            "replay with the suite file of the run (--suite)"
        )
    n = len(sel)
    executed = _agent_paths(sel, steps, "actions")
    has_intended = INTENDED_COLUMN in sel and sel[INTENDED_COLUMN].notna().all()
    chosen = _agent_paths(sel, steps, INTENDED_COLUMN) if has_intended else executed
    positions = np.empty((steps + 1, n, 2), dtype=np.int64)
    for i in range(n):
        positions[:, i] = replay_actions(tuple(starts[i]), executed[i])

    in_world, diverged, sim_dyn = _simulate(problem, chosen, positions)
    recorded = _recorded_dynamic(d, (scenario, instance, solver), steps)
    if recorded is not None:
        source, dynamic, approximate_from = DYNAMIC_FILE, recorded, None
        if recorded.shape != sim_dyn.shape or not np.array_equal(recorded, sim_dyn):
            notes.append(
                f"the simulator's obstacles differ from {DYNAMIC_FILE}; drew the recording"
            )
    else:
        source, dynamic = "simulator", sim_dyn
        approximate_from = None
        if problem.dynamic_count > 0:
            hit = sel["collisions"].to_numpy(np.int64) > 0
            doubt = (
                []
                if has_intended
                else _ambiguous_steps(dynamic, positions, in_world, executed, hit)
            )
            approximate_from = _first_doubt(doubt, diverged, notes)
    exact = approximate_from is None

    arrived, present = _arrivals(sel, problem.at_goal, positions, goals)
    failed = sel["failed"].astype(bool).to_numpy() if "failed" in sel else np.zeros(n, bool)
    if failed.any():
        ts = np.arange(steps + 1)[:, None]
        if diverged is None:
            gone = ~in_world & failed[None, :]
        else:  # last recorded move + 1: the earliest the agent can have failed
            last = np.array([len(decode_actions(str(a))) for a in sel["actions"]])
            gone = failed[None, :] & (ts > last[None, :] + 1)
            exact = False
            notes.append("failed agents are hidden after their last move")
            approximate_from = diverged + 1 if approximate_from is None else approximate_from
        present &= ~gone

    return Replay(
        scenario=scenario,
        instance=instance,
        solver=solver,
        grid=problem.grid,
        starts=starts,
        goals=goals,
        at_goal=problem.at_goal,
        max_steps=problem.max_steps,
        positions=positions,
        present=present,
        arrived=arrived,
        dynamic=dynamic,
        guidance=_guidance(run, sel, n),
        source=source,
        exact=exact,
        approximate_from=approximate_from,
        notes=tuple(notes),
    )


def _run_agents(agents: pd.DataFrame, scenario: str, instance: int, solver: str) -> pd.DataFrame:
    """The agent rows of one run, in agent order."""
    if agents.empty:
        return agents
    return agents[
        (agents["scenario"] == scenario)
        & (agents["instance"] == instance)
        & (agents["solver"] == solver)
    ].sort_values("agent")


def _simulate(
    problem: Any, chosen: np.ndarray, positions: np.ndarray
) -> tuple[np.ndarray, int | None, np.ndarray]:
    """Step the chosen actions through the simulator.

    Returns whether each agent is in the world at each step, the first step whose agent
    cells differ from ``positions`` (None if none) and the simulator's obstacle cells.
    """
    from mapfbench.sim import Simulator

    steps, n = positions.shape[0] - 1, positions.shape[1]
    sim = Simulator(problem, record_dynamic=True)
    in_world = np.ones((steps + 1, n), dtype=bool)
    in_world[0] = sim.in_world
    diverged: int | None = None
    for t in range(steps):
        sim.step(chosen[:, t])
        in_world[t + 1] = sim.in_world
        if diverged is None and not np.array_equal(sim.positions, positions[t + 1]):
            diverged = t
    sim_dyn = sim.dynamic_trajectory()
    assert sim_dyn is not None
    if sim_dyn.shape[0] < steps + 1:  # no obstacles: an empty (t+1, 0, 2) array
        sim_dyn = np.zeros((steps + 1, 0, 2), dtype=np.int64)
    return in_world, diverged, sim_dyn


def _first_doubt(doubt: list[int], diverged: int | None, notes: list[str]) -> int | None:
    """The first frame whose obstacles may differ from the run, noted in ``notes``."""
    firsts = [doubt[0] + 1] if doubt else []
    if diverged is not None:
        firsts.append(diverged + 1)
    if not firsts:
        return None
    first = min(firsts)
    why = (
        f"the simulator blocks agents off their recorded paths at step {diverged}"
        if diverged is not None
        else "a move was rolled back next to an obstacle"
    )
    notes.append(
        f"obstacles may differ from the run from step {first} on ({why}); "
        "rerun with --record-dynamic for an exact replay"
    )
    return first


def _arrivals(
    agents: pd.DataFrame, at_goal: str, positions: np.ndarray, goals: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per step and agent: whether it counts as arrived, and whether it is drawn."""
    reached = agents["reached"].astype(bool).to_numpy()
    arrival = pd.to_numeric(agents["arrival_step"], errors="coerce").fillna(-1).to_numpy(np.int64)
    ts = np.arange(positions.shape[0])[:, None]
    if at_goal == "disappear":
        arrived = reached[None, :] & (ts >= arrival[None, :])
        present = ~arrived | (ts == arrival[None, :])  # shown on its goal at arrival
    else:
        arrived = np.all(positions == goals[None, :, :], axis=2)
        present = np.ones_like(arrived)
    return arrived, present


def _guidance(run: pd.Series, agents: pd.DataFrame, n: int) -> list[list[GuidanceEvent]] | None:
    if GUIDANCE_COLUMN in agents and agents[GUIDANCE_COLUMN].notna().any():
        return [
            decode_guidance(str(g)) if isinstance(g, str) else [] for g in agents[GUIDANCE_COLUMN]
        ]
    raw = run.get(GUIDANCE_STAT)
    if isinstance(raw, str) and raw:
        try:
            per = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise ReplayError(f"{GUIDANCE_STAT} is not JSON: {exc}") from None
        return [decode_guidance(per.get(str(i), "")) for i in range(n)]
    return None
