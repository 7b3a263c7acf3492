"""Local workers die with `mapfbench run`: SIGKILL of the parent, and SIGTERM handled as SIGINT."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mapfbench.results import read_results
from tests.mapfbench.tiny_suites import free_scenario, suite_text

pytestmark = [
    pytest.mark.skipif(
        not Path("/proc/self/stat").exists(), reason="finds worker processes through /proc"
    ),
    pytest.mark.slow,
]

# A `mapfbench run` whose second solver sleeps in plan(), leaving a marker file first.
SCRIPT = """
import os, sys, time
from pathlib import Path
from mapfbench.cli import main
from mapfbench.solvers import Planner, register

@register("test-sleeps")
class Sleeps(Planner):
    def plan(self, problem, deadline=None):
        Path(os.environ["MARKERS"], f"{os.getpid()}-{problem.seed}").touch()
        time.sleep(600)

main(["run", "--scenario", sys.argv[1], "--out", sys.argv[2], "-j", "2", "-q"])
"""

SUITE = suite_text(
    "sleepy", 0, ["astar", "test-sleeps"], free_scenario("free", 2, 2), time_limit=300.0
)

WAIT_S = 60.0  # generous: how long the machine may take to start, or to reap, a process


def _ppid_and_state(pid: int) -> tuple[int, str] | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return int(fields[1]), fields[0]


def _alive(pid: int) -> bool:
    info = _ppid_and_state(pid)
    return info is not None and info[1] not in ("Z", "X")  # a zombie holds no memory


def _wait_for(what, condition) -> None:
    end = time.monotonic() + WAIT_S
    while not condition():
        if time.monotonic() > end:
            pytest.fail(f"still waiting after {WAIT_S:g} s for {what}")
        time.sleep(0.1)


def _start(tmp_path: Path) -> tuple[subprocess.Popen, set[int], Path]:
    """A run whose two workers both sleep in a job, with both astar jobs done."""
    (tmp_path / "suite.toml").write_text(SUITE)
    markers = tmp_path / "markers"
    markers.mkdir()
    out = tmp_path / "out"
    env = {**os.environ, "MARKERS": str(markers), "OMP_WAIT_POLICY": "PASSIVE"}
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "suite.toml"), str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Jobs go out in order (astar 0, sleeps 0, astar 1, sleeps 1): when both sleeping jobs
    # have started, in two workers, both astar jobs have finished.
    _wait_for("two sleeping workers", lambda: len(list(markers.iterdir())) == 2)
    workers = {int(p.name.split("-")[0]) for p in markers.iterdir()}
    assert len(workers) == 2 and all(_ppid_and_state(w)[0] == proc.pid for w in workers)
    return proc, workers, out


def test_workers_exit_when_the_parent_is_killed(tmp_path):
    proc, workers, _ = _start(tmp_path)
    try:
        proc.kill()  # SIGKILL: no handler, no finally
        proc.wait()
        _wait_for(f"workers {sorted(workers)} to exit", lambda: not any(map(_alive, workers)))
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


def test_sigterm_stops_the_workers_writes_the_finished_runs_and_exits_143(tmp_path):
    proc, workers, out = _start(tmp_path)
    try:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=WAIT_S)
        assert proc.returncode == 143, err
        assert f"terminated; finished runs are in {out} (continue with --resume)" in err
        assert "Traceback" not in err
        assert not any(map(_alive, workers))
        runs, _ = read_results(out)
        assert runs["solver"].tolist() == ["astar", "astar"]
        assert (out / "runs.parquet").exists() and not (out / "parts").exists()
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
