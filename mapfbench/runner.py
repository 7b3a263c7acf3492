"""Run every (instance x solver) job of a suite on a backend, with time limits and resume."""

from __future__ import annotations

from collections.abc import Callable, Generator
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

from mapfbench.job import GRACE_S, STATUSES, Job, JobResult, failure_result, run_job
from mapfbench.local_backend import execute
from mapfbench.ray_backend import execute_ray
from mapfbench.results import ResultWriter, done_keys, has_results, provenance
from mapfbench.scenario import Suite
from mapfbench.solvers import SolverSpec

__all__ = [
    "BACKENDS",
    "GRACE_S",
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

BACKENDS = ("local", "ray")
"""Where :func:`run_suite` runs jobs."""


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
        ``local``: worker processes on this machine
        (:func:`mapfbench.local_backend.execute`); ``ray``: Ray tasks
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
