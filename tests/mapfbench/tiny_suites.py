"""Tiny suite files for the run-layer tests: free maps, a few agents, seconds to run."""

from __future__ import annotations

__all__ = ["free_scenario", "suite_text"]


def free_scenario(name: str, instances: int, agents: int, *, max_steps: int = 30) -> str:
    """One ``[[scenario]]`` table: ``instances`` instances of ``agents`` agents on a free 6x6."""
    return f"""
[[scenario]]
name = "{name}"
instances = {instances}
max_steps = {max_steps}
[scenario.map]
generator = "free"
height = 6
width = 6
[scenario.agents]
count = {agents}
"""


def suite_text(
    name: str, seed: int, solvers: list[str], *scenarios: str, time_limit: float = 20.0
) -> str:
    """A suite file's text; its ``solvers`` list is on line 5."""
    listed = ", ".join(f'"{s}"' for s in solvers)
    return (
        f'[suite]\nname = "{name}"\nseed = {seed}\ntime_limit = {time_limit}\n'
        f"solvers = [{listed}]\n" + "".join(scenarios)
    )
