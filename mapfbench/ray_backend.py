"""Run a suite's jobs on a Ray cluster: the same jobs and results as the local workers."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Generator
from typing import Any

from mapfbench.errors import MapfbenchError
from mapfbench.job import GRACE_S, Job, JobResult, failure_result, run_job

__all__ = ["DEFAULT_RETRIES", "RAY_ENV", "START_SLACK_S", "BackendError", "execute_ray"]

RAY_ENV = {"OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}
"""Environment of every Ray worker: one thread each, never a busy-waiting OpenMP pool (jobs
run in parallel across workers, as with the local backend)."""

DEFAULT_RETRIES = 3
"""Times a job is resubmitted after the Ray worker running it died (a crash, a lost node)."""

START_SLACK_S = 15.0
"""Seconds allowed, on top of a job's time limit and ``GRACE_S``, between submitting a job and
its start on a worker (worker start-up, imports such as torch) before the job is cancelled."""


class BackendError(MapfbenchError):
    """The Ray backend cannot run: Ray is missing, or the cluster cannot be reached or failed."""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise BackendError(
            "the ray backend needs Ray: pip install 'mapfbench[ray]' (or use --backend local)"
        ) from None
    return ray


def execute_ray(
    jobs: list[Job],
    *,
    address: str | None = None,
    max_in_flight: int | None = None,
    retries: int = DEFAULT_RETRIES,
    start_slack: float = START_SLACK_S,
    task: Callable[[Job], JobResult] = run_job,
) -> Generator[tuple[Job, JobResult], None, None]:
    """Run jobs as Ray tasks, yielding ``(job, result)`` as they finish.

    Each job runs in a Ray worker process (one CPU). The rules of the local backend hold:
    a job still running ``time_limit + GRACE_S + start_slack`` seconds after it was
    submitted is cancelled (its worker killed) and gets a ``timeout`` row; a job whose worker
    dies (a solver that crashes its process, a lost node) is resubmitted up to ``retries``
    times, on any node, and then gets an ``error`` row. Results do not depend on where jobs
    run: each is a pure function of its fields.

    Parameters
    ----------
    jobs : list of Job
    address : str, optional
        Cluster to join (``ray://host:10001``, ``host:6379`` or ``auto``). Without it, and
        without a Ray already initialised in this process, a local Ray instance with
        ``max_in_flight`` CPUs is started, and shut down at the end.
    max_in_flight : int, optional
        Jobs submitted at a time (default: the cluster's CPUs). At most one job per CPU in
        flight lets every job start as soon as it is submitted, which the deadline assumes.
    retries : int
        Resubmissions of a job whose worker died.
    start_slack : float
        Seconds allowed for a submitted job to start (:data:`START_SLACK_S`).
    task : callable
        What a worker runs for one job (:func:`mapfbench.job.run_job`; tests substitute it).

    Raises
    ------
    BackendError
        At the call: Ray is not installed or the cluster cannot be reached. While iterating:
        the cluster failed (the results yielded so far stand; ``--resume`` continues).
    """
    if max_in_flight is not None and max_in_flight < 1:
        raise ValueError(f"max_in_flight must be at least 1, got {max_in_flight}")
    if retries < 0:
        raise ValueError(f"retries must be at least 0, got {retries}")
    # Checked and started here, before the first result is asked for, so that a missing Ray or
    # an unreachable cluster fails before any output is written.
    ray = _import_ray()
    started_here = False
    if not ray.is_initialized():
        init: dict[str, Any] = {
            "runtime_env": {"env_vars": dict(RAY_ENV)},
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": "ERROR",
        }
        if address is None:
            init["num_cpus"] = max_in_flight or os.cpu_count() or 1
            # Ray runs workers at nice 15; on a machine shared with anything else they would
            # starve and their step times (a metric) would measure the contention instead.
            init["_system_config"] = {"worker_niceness": 0}
        try:
            ray.init(address=address, **init)
        except Exception as exc:  # ConnectionError, RuntimeError, ... depending on the address
            where = address or "a local instance"
            raise BackendError(f"cannot start Ray on {where}: {exc}") from None
        started_here = True
    return _drive(ray, jobs, max_in_flight, retries, start_slack, task, shutdown=started_here)


def _call(task: Callable[[Job], JobResult], job: Job) -> JobResult:
    """The Ray task: ``task`` may be any picklable callable (``ray.remote`` wants a function)."""
    return task(job)


def _drive(
    ray: Any,
    jobs: list[Job],
    max_in_flight: int | None,
    retries: int,
    start_slack: float,
    task: Callable[[Job], JobResult],
    *,
    shutdown: bool,
) -> Generator[tuple[Job, JobResult], None, None]:
    in_flight: dict[Any, tuple[Job, float]] = {}
    try:
        window = max_in_flight or max(1, int(ray.cluster_resources().get("CPU", 1)))
        remote = ray.remote(num_cpus=1, max_retries=retries, retry_exceptions=False)(_call)
        pending = list(reversed(jobs))
        cancelled: set[Any] = set()
        while pending or in_flight:
            while pending and len(in_flight) < window:
                job = pending.pop()
                in_flight[remote.remote(task, job)] = (job, time.monotonic())
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=0.5)
            now = time.monotonic()
            for ref in ready:
                job, submitted = in_flight.pop(ref)
                yield job, _collect(ray, ref, job, now - submitted, ref in cancelled, retries)
                cancelled.discard(ref)
            for ref, (job, submitted) in in_flight.items():
                limit = job.time_limit + GRACE_S + start_slack
                if ref not in cancelled and now - submitted > limit:
                    ray.cancel(ref, force=True)
                    cancelled.add(ref)
    finally:
        for ref in in_flight:
            ray.cancel(ref, force=True)
        if shutdown:
            ray.shutdown()


def _collect(
    ray: Any, ref: Any, job: Job, elapsed: float, was_cancelled: bool, retries: int
) -> JobResult:
    try:
        return ray.get(ref)
    except ray.exceptions.TaskCancelledError:
        return failure_result(job, elapsed, "timeout")
    except ray.exceptions.RayTaskError as exc:  # the task raised (run_job catches solver faults)
        if was_cancelled:
            return failure_result(job, elapsed, "timeout")
        cause = exc.cause
        return failure_result(job, elapsed, f"ray task: {type(cause).__name__}: {cause}")
    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as exc:
        if was_cancelled:
            return failure_result(job, elapsed, "timeout")
        return failure_result(
            job, elapsed, f"ray worker died {retries + 1} times ({type(exc).__name__})"
        )
    except ray.exceptions.RayError as exc:
        raise BackendError(
            f"Ray failed running {job.key}: {type(exc).__name__}: {exc}; the finished runs are"
            " kept (continue with --resume)"
        ) from None
