"""Run every (instance x solver) job of a suite in worker processes, with time limits and resume."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable, Generator
from contextlib import closing
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import numpy as np

from mapfbench import __version__
from mapfbench.actions import IDLE, actions_of_moves, path_actions
from mapfbench.formats import four_connected_lengths
from mapfbench.metrics import agent_metrics, encode_actions, run_metrics
from mapfbench.problem import Problem
from mapfbench.results import ResultWriter, done_keys, has_results, provenance
from mapfbench.scenario import ScenarioSpec, Suite, build_problem, instance_seed
from mapfbench.sim import Simulator
from mapfbench.solvers import NoSolution, Planner, Policy, SolverSpec, make

__all__ = [
    "BACKENDS",
    "STATUSES",
    "Job",
    "JobResult",
    "RunSummary",
    "execute",
    "failure_result",
    "plan_jobs",
    "run_job",
    "run_suite",
]

STATUSES = ("ok", "timeout", "error", "invalid_plan", "no_solution", "not_applicable")
"""``ok``: the solver ran to the end (``success`` says whether every agent arrived)."""

BACKENDS = ("local", "ray")
"""Where :func:`run_suite` runs jobs."""

GRACE_S = 2.0
"""Extra seconds past a job's time limit before its worker is killed (the solver had its
chance to stop by itself)."""


@dataclass(frozen=True)
class Job:
    """One instance x solver: a pure function of these fields."""

    suite: Suite
    scenario: ScenarioSpec
    instance: int
    solver: SolverSpec
    time_limit: float
    record_dynamic: bool = False

    @property
    def key(self) -> tuple[str, int, str]:
        return (self.scenario.name, self.instance, self.solver.label)


@dataclass
class JobResult:
    run: dict[str, Any]
    agents: list[dict[str, Any]] = field(default_factory=list)
    dynamic: list[dict[str, Any]] = field(default_factory=list)


def _base_row(job: Job) -> dict[str, Any]:
    sc = job.scenario
    return {
        "suite": job.suite.name,
        "scenario": sc.name,
        "instance": job.instance,
        "seed": instance_seed(job.suite.seed, sc.name, job.instance),
        "solver": job.solver.label,
        "solver_name": job.solver.name,
        "solver_params": json.dumps(job.solver.kwargs(), sort_keys=True),
        "kind": None,
        "status": "error",
        "message": "",
        "at_goal": sc.at_goal,
        "collision": sc.collision,
        "time_limit_s": job.time_limit,
        "mapfbench_version": __version__,
        "success": False,
    }


def _problem_columns(problem: Problem) -> dict[str, Any]:
    meta = dict(problem.meta)
    return {
        "n_agents": problem.num_agents,
        "map": meta.get("map"),
        "height": problem.grid.height,
        "width": problem.grid.width,
        "static_density": meta.get("static_density"),
        "dynamic_density": meta.get("dynamic_density"),
        "dynamic_count": problem.dynamic_count,
        "manhattan": meta.get("manhattan"),
        "max_steps": problem.max_steps,
    }


def _check_paths(problem: Problem, paths: object) -> list[np.ndarray]:
    """Validate a planner's output shape; raises ValueError describing the first defect."""
    if not isinstance(paths, (list, tuple)) or len(paths) != problem.num_agents:
        n = len(paths) if isinstance(paths, (list, tuple)) else type(paths).__name__
        raise ValueError(f"expected {problem.num_agents} paths, got {n}")
    grid = problem.grid
    out = []
    for i, p in enumerate(paths):
        arr = np.asarray(p, dtype=np.int64)
        if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0:
            raise ValueError(f"agent {i}: a path must be a non-empty list of (row, col)")
        if not np.array_equal(arr[0], problem.starts[i]):
            raise ValueError(f"agent {i}: path starts at {tuple(arr[0])}, not at its start")
        jumps = np.abs(np.diff(arr, axis=0)).sum(axis=1)
        if (jumps > 1).any():
            t = int(np.argmax(jumps > 1))
            raise ValueError(
                f"agent {i}: jump from {tuple(arr[t])} to {tuple(arr[t + 1])} at t={t}"
            )
        inside = (arr >= 0).all(axis=1) & (arr[:, 0] < grid.height) & (arr[:, 1] < grid.width)
        if not inside.all() or grid.blocked[arr[:, 0], arr[:, 1]].any():
            raise ValueError(f"agent {i}: path enters an obstacle or leaves the map")
        out.append(arr)
    return out


def _chosen(sim: Simulator, actions: np.ndarray) -> np.ndarray:
    """The actions that count this step: those of active agents, Idle for the others."""
    return np.where(sim.active, actions, IDLE).astype(np.int8)


def _execute_plan(
    problem: Problem, sim: Simulator, paths: list[np.ndarray], chosen: list[np.ndarray]
) -> str | None:
    """Step the plan through the simulator; the first conflict's description, or None."""
    horizon = max(len(p) for p in paths) - 1
    while not sim.done and sim.t < horizon:
        t = sim.t
        actions = np.array([path_actions(p, t) for p in paths], dtype=np.int64)
        chosen.append(_chosen(sim, actions))
        sim.step(actions)
        if sim.step_conflicts:
            bad = [
                i
                for i, p in enumerate(paths)
                if not np.array_equal(sim.positions[i], p[min(t + 1, len(p) - 1)])
            ]
            return f"conflict at t={t} -> {t + 1} involving agents {bad[:5]}"
    return None


def _execute_policy(
    problem: Problem, sim: Simulator, policy: Policy, deadline: float, chosen: list[np.ndarray]
) -> tuple[str, str, list[float]]:
    per_agent_ms: list[float] = []
    n = problem.num_agents
    while not sim.done:
        obs = sim.observe(policy.observability, policy.radius)
        active = int(sim.active.sum())
        t0 = time.perf_counter()
        actions = policy.act(obs)
        dt = time.perf_counter() - t0
        per_agent_ms.append(dt * 1e3 / max(active, 1))
        arr = np.asarray(actions)
        if arr.shape != (n,) or not np.issubdtype(arr.dtype, np.integer):
            return (
                "error",
                f"act() returned {arr.dtype} array of shape {arr.shape}, expected ({n},) ints",
                per_agent_ms,
            )
        if ((arr < 0) | (arr > IDLE))[sim.active].any():
            return "error", "act() returned an action outside 0..4", per_agent_ms
        chosen.append(_chosen(sim, arr))
        sim.step(arr)
        if time.perf_counter() > deadline:
            return "timeout", f"time limit reached at step {sim.t}", per_agent_ms
    return "ok", "", per_agent_ms


def run_job(job: Job) -> JobResult:
    """Run one job in this process and return its rows; never raises for solver faults."""
    t_start = time.perf_counter()
    row = _base_row(job)
    try:
        problem = build_problem(job.suite, job.scenario, job.instance)
    except Exception as exc:
        row["message"] = f"instance: {type(exc).__name__}: {exc}"
        row["wall_time_s"] = time.perf_counter() - t_start
        return JobResult(row)
    row.update(_problem_columns(problem))
    try:
        solver = make(job.solver)
    except Exception as exc:
        row["message"] = f"{type(exc).__name__}: {exc}"
        row["wall_time_s"] = time.perf_counter() - t_start
        return JobResult(row)
    row["kind"] = solver.kind
    deadline = t_start + job.time_limit
    step_ms: list[float] = []
    chosen: list[np.ndarray] = []  # per step, the actions given to the simulator
    try:
        sim = Simulator(problem, record_dynamic=job.record_dynamic)
        if isinstance(solver, Planner):
            if problem.dynamic_count > 0 and not solver.handles_dynamic:
                row["status"] = "not_applicable"
                row["message"] = "a planner cannot account for uncontrolled dynamic obstacles"
                row["wall_time_s"] = time.perf_counter() - t_start
                return JobResult(row)
            t0 = time.perf_counter()
            try:
                raw = solver.plan(problem, deadline)
            except NoSolution as exc:
                row.update(status="no_solution", message=str(exc))
                raw = None
            except TimeoutError as exc:
                row.update(status="timeout", message=str(exc) or "planner hit its time limit")
                raw = None
            row["plan_time_s"] = time.perf_counter() - t0
            if raw is not None:
                try:
                    paths = _check_paths(problem, raw)
                except ValueError as exc:
                    row.update(status="invalid_plan", message=str(exc))
                else:
                    conflict = _execute_plan(problem, sim, paths, chosen)
                    if conflict:
                        row.update(status="invalid_plan", message=conflict)
                    else:
                        row["status"] = "ok"
        elif isinstance(solver, Policy):
            t0 = time.perf_counter()
            solver.reset(problem)
            row["plan_time_s"] = time.perf_counter() - t0
            status, message, step_ms = _execute_policy(problem, sim, solver, deadline, chosen)
            row.update(status=status, message=message)
        else:
            row["message"] = f"{type(solver).__name__} is neither a Planner nor a Policy"
            return JobResult(row)
        for k, v in solver.stats().items():
            row[f"stat_{k}"] = v
    except Exception as exc:
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        row["status"] = "error"
        row["message"] = f"{type(exc).__name__}: {exc}{where}"
        row["wall_time_s"] = time.perf_counter() - t_start
        return JobResult(row)

    agents: list[dict[str, Any]] = []
    if row["status"] in ("ok", "timeout"):
        shortest = four_connected_lengths(problem.grid, problem.starts, problem.goals)
        agents = agent_metrics(
            problem,
            sim.reached(),
            sim.arrival_step,
            sim.collisions,
            sim.executed_actions(),
            failed=sim.failed,
            shortest=shortest,
        )
        row.update(run_metrics(problem, agents))
        intended = (
            np.stack(chosen, axis=1) if chosen else np.zeros((problem.num_agents, 0), np.int8)
        )
        for a, acts in zip(agents, intended, strict=True):
            # chosen (not executed) actions: replaying them through the simulator reproduces
            # the run exactly, dynamic obstacles included (mapfbench.replay)
            moved = np.nonzero(acts != IDLE)[0]
            a["intended"] = encode_actions(acts[: int(moved[-1]) + 1] if len(moved) else acts[:0])
        if row["status"] != "ok":
            row["success"] = False
        row["steps"] = sim.t
    row["step_time_ms_mean"] = float(np.mean(step_ms)) if step_ms else math.nan
    row["step_time_ms_max"] = float(np.max(step_ms)) if step_ms else math.nan
    row["wall_time_s"] = time.perf_counter() - t_start
    key = {"scenario": row["scenario"], "instance": row["instance"], "solver": row["solver"]}
    for a in agents:
        a.update(key)
    dynamic: list[dict[str, Any]] = []
    traj = sim.dynamic_trajectory() if job.record_dynamic else None
    if traj is not None and traj.shape[1] > 0:
        delta = np.diff(traj, axis=0)
        codes = actions_of_moves(delta)
        for j in range(traj.shape[1]):
            dynamic.append(
                {
                    **key,
                    "obstacle": j,
                    "start_row": int(traj[0, j, 0]),
                    "start_col": int(traj[0, j, 1]),
                    "actions": encode_actions(codes[:, j]),
                }
            )
    return JobResult(row, agents, dynamic)


def plan_jobs(
    suite: Suite,
    solvers: list[SolverSpec] | None = None,
    *,
    limit: int | None = None,
    time_limit: float | None = None,
    record_dynamic: bool = False,
) -> list[Job]:
    """All jobs of a suite in a fixed order (scenario, instance, solver)."""
    jobs = []
    for sc in suite.scenarios:
        n = sc.instances if limit is None else min(limit, sc.instances)
        for i in range(n):
            for spec in solvers if solvers else sc.solvers:
                tl = time_limit if time_limit is not None else sc.time_limit
                jobs.append(Job(suite, sc, i, spec, tl, record_dynamic))
    return jobs


def failure_result(job: Job, elapsed: float, why: str) -> JobResult:
    """The row of a job that was killed (``why == "timeout"``) or whose worker failed."""
    row = _base_row(job)
    row.update(status="timeout" if why == "timeout" else "error", wall_time_s=elapsed)
    row["message"] = (
        f"killed after {elapsed:.1f} s (time limit {job.time_limit:g} s)"
        if why == "timeout"
        else why
    )
    return JobResult(row)


def _worker_main(conn: Connection) -> None:
    # Worker processes each use one thread: jobs run in parallel across processes, and two
    # busy-waiting thread pools on two cores ruin throughput.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        try:
            result = run_job(job)
        except BaseException as exc:  # keep the worker alive: the row records the fault
            result = failure_result(job, 0.0, f"worker: {type(exc).__name__}: {exc}")
        conn.send(result)


@dataclass
class _Worker:
    process: mp.process.BaseProcess
    conn: Connection
    job: Job | None = None
    started: float = 0.0


def _context() -> Any:
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


def execute(
    jobs: list[Job], n_workers: int = 1, on_result: Callable[[Job, JobResult], None] | None = None
) -> Generator[tuple[Job, JobResult], None, None]:
    """Run jobs in ``n_workers`` worker processes, yielding results as they finish.

    A job that overruns its time limit by more than :data:`GRACE_S` has its worker killed and
    replaced; a worker that dies gives an ``error`` row. Results are independent of
    ``n_workers``: each job is a pure function of its fields.
    """
    ctx = _context()
    pending = list(reversed(jobs))
    workers: list[_Worker] = []

    def spawn() -> _Worker:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(child,), daemon=True)
        proc.start()
        child.close()
        return _Worker(proc, parent)

    try:
        for _ in range(max(1, min(n_workers, len(jobs)))):
            workers.append(spawn())
        while pending or any(w.job is not None for w in workers):
            for w in workers:
                if w.job is None and pending:
                    w.job = pending.pop()
                    w.started = time.monotonic()
                    w.conn.send(w.job)
            busy = [w for w in workers if w.job is not None]
            ready = wait([w.conn for w in busy], timeout=0.2)
            now = time.monotonic()
            for w in busy:
                job = w.job
                assert job is not None
                result: JobResult | None = None
                replace = False
                if w.conn in ready:
                    try:
                        result = w.conn.recv()
                    except (EOFError, OSError):
                        code = w.process.exitcode
                        w.process.join(timeout=1)
                        code = w.process.exitcode if code is None else code
                        result = failure_result(
                            job, now - w.started, f"worker process died (exit code {code})"
                        )
                        replace = True
                elif now - w.started > job.time_limit + GRACE_S:
                    result = failure_result(job, now - w.started, "timeout")
                    replace = True
                if result is None:
                    continue
                if replace:
                    w.process.kill()
                    w.process.join()
                    w.conn.close()
                    fresh = spawn()
                    w.process, w.conn = fresh.process, fresh.conn
                w.job = None
                yield job, result
    finally:
        for w in workers:
            try:
                if w.process.is_alive():
                    if w.job is None:
                        w.conn.send(None)
                        w.process.join(timeout=2)
                    if w.process.is_alive():
                        w.process.kill()
                        w.process.join()
            except (OSError, BrokenPipeError):
                pass
            w.conn.close()


@dataclass(frozen=True)
class RunSummary:
    """What :func:`run_suite` did."""

    total: int
    skipped: int
    ran: int
    errors: int
    unsolved: int
    out: Path


def run_suite(
    suite: Suite,
    out: str | Path,
    *,
    solvers: list[SolverSpec] | None = None,
    jobs: int | None = None,
    limit: int | None = None,
    time_limit: float | None = None,
    resume: bool = False,
    record_dynamic: bool = False,
    progress: Callable[[int, int, int], None] | None = None,
    command: str | None = None,
    backend: str = "local",
    ray_address: str | None = None,
) -> RunSummary:
    """Run a suite and write ``out/runs.parquet`` and ``out/agents.parquet``.

    Parameters
    ----------
    jobs : int, optional
        Jobs run at once: worker processes of the local backend (default 1), jobs in flight
        on Ray (default: the cluster's CPUs).
    backend : {"local", "ray"}
        ``local``: worker processes on this machine (:func:`execute`); ``ray``: Ray tasks
        (:func:`mapfbench.ray_backend.execute_ray`). The results are the same.
    ray_address : str, optional
        Ray cluster to join; without it the ray backend starts a local Ray instance.
    resume : bool
        Skip jobs whose (scenario, instance, solver) is already in ``out``; without it an
        ``out`` that holds results is refused with ``FileExistsError``.
    progress : callable, optional
        Called as ``progress(done, failures, total)`` after each job.
    """
    out = Path(out)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if ray_address is not None and backend != "ray":
        raise ValueError("ray_address needs backend='ray'")
    if has_results(out) and not resume:
        raise FileExistsError(f"{out} already holds results; pass --resume or choose another --out")
    all_jobs = plan_jobs(
        suite, solvers, limit=limit, time_limit=time_limit, record_dynamic=record_dynamic
    )
    done = done_keys(out) if resume else set()
    todo = [j for j in all_jobs if j.key not in done]
    meta = provenance(
        suite=suite.name,
        suite_file=str(suite.path),
        suite_sha256=suite.sha256,
        suite_seed=suite.seed,
        solvers={s.label: s.kwargs() for s in {s for j in all_jobs for s in [j.solver]}},
        command=command,
    )
    results: Generator[tuple[Job, JobResult], None, None]
    if backend == "ray":
        from mapfbench.ray_backend import execute_ray

        results = execute_ray(todo, address=ray_address, max_in_flight=jobs)
    else:
        results = execute(todo, jobs or 1)
    writer = ResultWriter(out, meta)
    errors = unsolved = 0
    finished = 0
    # Closing the generator stops the workers (or shuts down the Ray started here) before the
    # writer flushes: every finished job is on disk, whatever interrupted the loop.
    try:
        with closing(results):
            for _, result in results:
                writer.add(result.run, result.agents, result.dynamic)
                finished += 1
                if result.run["status"] not in ("ok", "not_applicable"):
                    errors += 1
                elif result.run["status"] == "ok" and not result.run.get("success"):
                    unsolved += 1
                if progress:
                    progress(finished, errors + unsolved, len(todo))
    finally:
        writer.close()
    return RunSummary(len(all_jobs), len(all_jobs) - len(todo), finished, errors, unsolved, out)
