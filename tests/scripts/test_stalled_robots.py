"""scripts/stalled_robots.py: what robots that did not arrive did at the end."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_PATH = Path(__file__).resolve().parents[2] / "scripts" / "stalled_robots.py"
_spec = importlib.util.spec_from_file_location("stalled_robots", _PATH)
assert _spec is not None and _spec.loader is not None
stalled_script = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(stalled_script)

U, D, L, R, W = 0, 1, 2, 3, 4


def test_an_up_wait_down_cycle_is_stalled() -> None:
    acts = np.array([R] * 10 + [U, W, D] * 12, dtype=np.int8)
    assert stalled_script.classify((5, 0), acts, acts) == "stalled"


def test_rolled_back_moves_are_pushing() -> None:
    chosen = np.array([R] * 10 + [D, W] * 15, dtype=np.int8)
    executed = np.array([R] * 10, dtype=np.int8)  # trailing idles are not stored
    assert stalled_script.classify((5, 0), executed, chosen) == "pushing"


def test_a_robot_still_on_its_way_is_moving() -> None:
    acts = np.array([R] * 40, dtype=np.int8)
    assert stalled_script.classify((5, 0), acts, acts) == "moving"
