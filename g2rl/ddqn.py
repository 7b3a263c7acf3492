"""Double DQN (van Hasselt et al. 2016): targets, the weighted loss and one learner update."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch: no busy-waiting pools

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from g2rl.replay import ReplayBatch

__all__ = ["UpdateStats", "ddqn_loss", "ddqn_update", "double_dqn_targets"]


@torch.no_grad()
def double_dqn_targets(
    online: nn.Module,
    target: nn.Module,
    reward: torch.Tensor,
    next_state: torch.Tensor,
    terminal: torch.Tensor,
    gamma: float,
    horizon: torch.Tensor | None = None,
) -> torch.Tensor:
    """Targets of equation (2): ``Y = R`` where ``terminal``, else ``R + gamma Q(S', a*; theta-)``.

    With n-step transitions (``horizon`` h, R the discounted sum of h rewards, S' the state h
    steps later) the bootstrap is discounted by ``gamma ** h``.

    ``a* = argmax_a Q(S', a; theta)`` is chosen by the online network and evaluated by the target
    network (section "Local RL Planner"). No gradient flows through the targets.

    Parameters
    ----------
    online, target : torch.nn.Module
        Networks mapping states to ``(B, actions)`` Q-values; two distinct objects.
    reward : torch.Tensor, shape (B,)
    next_state : torch.Tensor, shape (B, ...)
    terminal : torch.Tensor of bool, shape (B,)
        The next cell is the goal.
    gamma : float
        Discount.
    horizon : torch.Tensor of int, shape (B,), optional
        Steps h of each transition (1 where omitted).

    Returns
    -------
    torch.Tensor, shape (B,), float32
    """
    if online is target:
        raise ValueError("the target network must be a separate copy, not the online network")
    best = online(next_state).argmax(dim=1, keepdim=True)
    q_next = target(next_state).gather(1, best).squeeze(1)
    reward = reward.to(torch.float32)
    discount = (
        torch.full_like(reward, gamma)
        if horizon is None
        else torch.pow(torch.tensor(gamma, dtype=torch.float64), horizon.to(torch.float64)).float()
    )
    return torch.where(terminal.to(torch.bool), reward, reward + discount * q_next)


def ddqn_loss(q_sa: torch.Tensor, targets: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of ``weights * (Y - Q(S, a))**2`` (one importance weight per sample).

    With all weights 1 this is the paper's loss (section "Local RL Planner"); prioritized replay
    multiplies each sample's squared TD error by its own weight (Schaul et al. 2016).
    """
    if not q_sa.shape == targets.shape == weights.shape or q_sa.dim() != 1:
        raise ValueError(
            "q_sa, targets and weights must be equal (B,) vectors, got"
            f" {tuple(q_sa.shape)}, {tuple(targets.shape)}, {tuple(weights.shape)}"
        )
    return (weights * (targets - q_sa).pow(2)).mean()


@dataclass(frozen=True)
class UpdateStats:
    """What one gradient update measured."""

    loss: float
    """The weighted loss before the step."""
    td_error: np.ndarray
    """(B,) float64 ``Y - Q(S, a)``, for the new priorities."""
    q_mean: float
    """Mean Q(S, a) over the batch."""


def ddqn_update(
    online: nn.Module,
    target: nn.Module,
    optimizer: torch.optim.Optimizer,
    batch: ReplayBatch,
    gamma: float,
    max_grad_norm: float | None = None,
) -> UpdateStats:
    """One Double DQN gradient step on a replay batch (uint8 states go to the network as is)."""
    state = torch.from_numpy(batch.state)
    next_state = torch.from_numpy(batch.next_state)
    action = torch.from_numpy(batch.action).long()
    reward = torch.from_numpy(batch.reward)
    terminal = torch.from_numpy(batch.terminal)
    weight = torch.from_numpy(batch.weight)
    horizon = torch.from_numpy(batch.horizon)
    targets = double_dqn_targets(online, target, reward, next_state, terminal, gamma, horizon)
    q_sa = online(state).gather(1, action[:, None]).squeeze(1)
    loss = ddqn_loss(q_sa, targets, weight)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if max_grad_norm is not None and max_grad_norm > 0:
        nn.utils.clip_grad_norm_(online.parameters(), max_grad_norm)
    optimizer.step()
    td = (targets - q_sa.detach()).double().numpy()
    return UpdateStats(loss=float(loss.item()), td_error=td, q_mean=float(q_sa.mean().item()))
