"""scripts/near_goal_actions.py: how a policy acts within a few cells of its goal."""

from __future__ import annotations

import torch
from torch import nn

from g2rl.config import G2RLConfig
from g2rl.env import TrainingEnv
from tests.scripts import load_script

near_goal = load_script("near_goal_actions")

FREE = G2RLConfig(
    map_size=20,
    fov=5,
    map_families=("free",),
    static_density=(0.0,),
    dynamic_density=(0.0,),
    near_goal_share=1.0,
    near_goal_radius=6,
)
# the guidance cell beside the centre of a 5 x 5 view, per action: up, down, left, right
BESIDE = ((1, 2), (3, 2), (2, 1), (2, 3))


class FollowsGuidance(nn.Module):
    """Moves onto the guidance cell beside the robot in the newest frame."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        guide = x[:, -1, :, :, 3] > 0
        q = torch.zeros(len(x), 5)
        for a, (r, c) in enumerate(BESIDE):
            q[:, a] = guide[:, r, c].float()
        return q


class Idles(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        q = torch.zeros(len(x), 5)
        q[:, 4] = 1.0
        return q


def test_following_the_guidance_on_a_free_map_always_gets_closer() -> None:
    row = near_goal.near_goal_actions(FollowsGuidance(), TrainingEnv(FREE, 5, 8), 60)
    assert row["episodes"] > 20 and row["success"] == 1.0
    for d in (1, 2, 3):
        assert row[f"d{d}_steps"] > 10
        assert row[f"d{d}_chose_closer"] == row[f"d{d}_got_closer"] == 1.0
    # the stand-in's Q: 1 for the move onto the guidance (the goal, at d = 1), else 0
    assert (row["d1_q_goal"], row["d1_q_idle"], row["d1_q_other"]) == (1.0, 0.0, 0.0)


def test_a_policy_that_waits_never_gets_closer() -> None:
    row = near_goal.near_goal_actions(Idles(), TrainingEnv(FREE, 5, 8), 40)
    assert row["success"] == 0.0
    assert row["d1_steps"] + row["d2_steps"] > 0
    for d in (1, 2, 3, 4):
        if row[f"d{d}_steps"]:
            assert row[f"d{d}_chose_closer"] == row[f"d{d}_got_closer"] == 0.0
