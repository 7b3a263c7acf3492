"""Run jobs in worker processes on this machine, with time limits: the local backend."""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Generator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from mapfbench.job import GRACE_S, Job, JobResult, failure_result, run_job

__all__ = ["PARENT_POLL_S", "execute"]

PARENT_POLL_S = 0.5
"""Seconds between a worker's checks that the process that started it is still alive."""

_PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal a process gets when its parent dies


def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:  # re-parented: whoever started us is gone
            os._exit(1)
        time.sleep(PARENT_POLL_S)


def _die_with_parent(parent: int, parent_main_thread: bool) -> None:
    """Make this worker exit when its parent process goes, however it goes (SIGKILL too).

    On Linux the kernel sends SIGKILL at once (``PR_SET_PDEATHSIG``; only when the parent
    forked from its main thread, since the signal follows the forking thread, not the
    process); everywhere a daemon thread polls the parent id every :data:`PARENT_POLL_S`.
    """
    if parent_main_thread and sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _worker_main(conn: Connection, parent: int, parent_main_thread: bool) -> None:
    _die_with_parent(parent, parent_main_thread)
    # The parent handles interrupts and stops the workers itself: a Ctrl-C reaching the
    # whole process group must not turn the running jobs into error rows, and a SIGTERM
    # handler inherited from the parent (``mapfbench run``'s) is the parent's business.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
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
    """A worker process and the job it runs now (mutable: the pool reuses the slot)."""

    process: mp.process.BaseProcess
    conn: Connection
    job: Job | None = None
    started: float = 0.0


def _context() -> Any:
    # fork where there is one: a worker starts without re-importing solvers and torch
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


def execute(jobs: list[Job], n_workers: int = 1) -> Generator[tuple[Job, JobResult], None, None]:
    """Run jobs in ``n_workers`` worker processes, yielding ``(job, result)`` as they finish.

    A job that overruns its time limit by more than :data:`~mapfbench.job.GRACE_S` has its
    worker killed and replaced (a ``timeout`` row); a worker that dies gives an ``error`` row.
    Results are independent of ``n_workers``: each job is a pure function of its fields.
    Closing the generator stops the workers, and a worker exits by itself when the process
    that started it dies (even by SIGKILL).
    """
    ctx = _context()
    pending = list(reversed(jobs))
    workers: list[_Worker] = []

    def spawn() -> _Worker:
        parent, child = ctx.Pipe()
        main = threading.current_thread() is threading.main_thread()
        proc = ctx.Process(target=_worker_main, args=(child, os.getpid(), main), daemon=True)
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
