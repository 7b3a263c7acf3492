"""Train the tabular agent in ``mapfbench.env`` for a few seconds and save its Q-table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import mapfbench
from mapfbench.env import EnvContext
from mapfbench_example.tabular import N_ACTIONS, N_STATES, TABLE, state

__all__ = ["SUITE", "ShapedReward", "train"]

SUITE = Path(__file__).with_name("train.toml")
"""The training scenario: one robot on random 10x10 maps with dynamic obstacles."""


class ShapedReward:
    """1 on arrival, -0.5 on a collision, -0.02 per step, plus 0.1 per cell of Manhattan
    distance gained towards the goal (a callable reward: ``fn(ctx, agents) -> rewards``).
    """

    def __init__(self) -> None:
        self.before: np.ndarray | None = None

    def distance(self, ctx: EnvContext) -> np.ndarray:
        return np.abs(ctx.sim.positions - ctx.problem.goals).sum(axis=1)

    def __call__(self, ctx: EnvContext, agents: np.ndarray) -> np.ndarray:
        now = self.distance(ctx)
        if self.before is None or ctx.sim.t == 1:
            self.before = np.abs(ctx.problem.starts - ctx.problem.goals).sum(axis=1)
        gained = (self.before - now)[agents]
        self.before = now
        base = np.where(ctx.arrived[agents], 1.0, np.where(ctx.collided[agents], -0.5, -0.02))
        return base + 0.1 * gained


def train(
    episodes: int = 300, seed: int = 0, alpha: float = 0.2, gamma: float = 0.95
) -> np.ndarray:
    """Epsilon-greedy Q-learning on random instances of :data:`SUITE`; the Q-table."""
    env = mapfbench.make_env(
        SUITE, observation="local", observation_options={"radius": 1}, reward=ShapedReward()
    )
    rng = np.random.default_rng(seed)
    q = np.zeros((N_STATES, N_ACTIONS))
    for episode in range(episodes):
        eps = max(0.05, 1.0 - episode / (0.7 * episodes))
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        s, done = state(obs), False
        while not done:
            a = int(rng.integers(N_ACTIONS)) if rng.random() < eps else int(np.argmax(q[s]))
            obs, r, terminated, truncated, _ = env.step(a)
            s2 = state(obs)
            target = r + (0.0 if terminated else gamma * q[s2].max())
            q[s, a] += alpha * (target - q[s, a])
            s, done = s2, terminated or truncated
    return q


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=TABLE)
    args = parser.parse_args()
    q = train(args.episodes, args.seed)
    args.out.write_text(json.dumps(np.round(q, 4).tolist()))
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
