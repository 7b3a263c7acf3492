"""Double DQN: the target of equation (2) by hand, the importance-weighted loss, one update."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import copy

import numpy as np
import pytest
import torch
from torch import nn

from g2rl.ddqn import ddqn_loss, ddqn_update, double_dqn_targets
from g2rl.replay import ReplayBatch

# Q-values of three next states (rows) and three actions, one table per network.
Q_ONLINE = [[1.0, 3.0, 2.0], [0.5, 0.2, 0.1], [0.0, 0.0, 7.0]]
Q_TARGET = [[10.0, 20.0, 30.0], [40.0, 50.0, 60.0], [-1.0, -2.0, -3.0]]


def _table_net(q: list[list[float]]) -> nn.Linear:
    """A tiny network: one-hot state i -> row i of ``q``."""
    net = nn.Linear(len(q), len(q[0]), bias=False)
    with torch.no_grad():
        net.weight.copy_(torch.tensor(q).T)
    return net


def test_double_dqn_target_by_hand() -> None:
    online, target = _table_net(Q_ONLINE), _table_net(Q_TARGET)
    next_state = torch.eye(3)
    reward = torch.tensor([0.1, -0.01, 0.5])
    terminal = torch.tensor([False, False, True])
    y = double_dqn_targets(online, target, reward, next_state, terminal, gamma=0.9)
    # row 0: online argmax = 1 -> target 20; row 1: argmax 0 -> target 40; row 2 terminal: Y = R
    expected = torch.tensor([0.1 + 0.9 * 20.0, -0.01 + 0.9 * 40.0, 0.5])
    torch.testing.assert_close(y, expected)
    # not the plain DQN target r + gamma max_a Q_target (30 and 60)
    assert y[0] != pytest.approx(0.1 + 0.9 * 30.0)
    assert not y.requires_grad


def test_n_step_targets_discount_the_bootstrap_by_gamma_to_the_horizon() -> None:
    online, target = _table_net(Q_ONLINE), _table_net(Q_TARGET)
    reward = torch.tensor([0.3, 0.3, 0.3])
    terminal = torch.tensor([False, False, True])
    horizon = torch.tensor([1, 3, 4])
    y = double_dqn_targets(online, target, reward, torch.eye(3), terminal, 0.9, horizon)
    # the bootstrap of row 1 (target 40) is 3 steps away; the terminal row is the return alone
    torch.testing.assert_close(y, torch.tensor([0.3 + 0.9 * 20.0, 0.3 + 0.9**3 * 40.0, 0.3]))


def test_targets_need_two_distinct_networks() -> None:
    net = _table_net(Q_ONLINE)
    with pytest.raises(ValueError, match="separate copy"):
        double_dqn_targets(
            net, net, torch.zeros(3), torch.eye(3), torch.zeros(3, dtype=torch.bool), 0.9
        )


def test_loss_weights_each_sample() -> None:
    q = torch.tensor([1.0, 2.0, 3.0])
    y = torch.tensor([2.0, 0.0, 3.5])
    w = torch.tensor([1.0, 0.5, 0.25])
    # (1*1 + 0.5*4 + 0.25*0.25) / 3
    assert ddqn_loss(q, y, w).item() == pytest.approx((1.0 + 2.0 + 0.0625) / 3)
    assert ddqn_loss(q, y, torch.ones(3)).item() == pytest.approx((1.0 + 4.0 + 0.25) / 3)
    with pytest.raises(ValueError, match="equal"):
        ddqn_loss(q, y, torch.tensor(1.0))  # a scalar weight is refused


class _Tiny(nn.Module):
    """A small network on (B, 1, 3, 3, 4) uint8 states."""

    def __init__(self) -> None:
        super().__init__()
        self.fc = nn.Linear(36, 5)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(x.reshape(x.shape[0], -1).float() / 255.0)


def _batch(rng: np.random.Generator, n: int = 8) -> ReplayBatch:
    state = rng.integers(0, 256, size=(n, 1, 3, 3, 4), dtype=np.uint8)
    return ReplayBatch(
        idx=np.arange(n),
        state=state,
        action=rng.integers(0, 5, size=n),
        reward=rng.normal(size=n).astype(np.float32),
        next_state=rng.integers(0, 256, size=(n, 1, 3, 3, 4), dtype=np.uint8),
        terminal=rng.random(n) < 0.3,
        horizon=np.ones(n, dtype=np.int64),
        weight=rng.uniform(0.2, 1.0, size=n).astype(np.float32),
    )


def test_update_steps_the_online_network_only_and_reports_td_errors() -> None:
    torch.manual_seed(0)
    online = _Tiny()
    target = copy.deepcopy(online)
    before_online = copy.deepcopy(online.state_dict())
    before_target = copy.deepcopy(target.state_dict())
    batch = _batch(np.random.default_rng(0))
    s = torch.from_numpy(batch.state)
    y = double_dqn_targets(
        online,
        target,
        torch.from_numpy(batch.reward),
        torch.from_numpy(batch.next_state),
        torch.from_numpy(batch.terminal),
        0.99,
    )
    q = online(s).gather(1, torch.from_numpy(batch.action)[:, None]).squeeze(1)
    expected_loss = (torch.from_numpy(batch.weight) * (y - q) ** 2).mean().item()
    opt = torch.optim.RMSprop(online.parameters(), lr=1e-2)
    stats = ddqn_update(online, target, opt, batch, gamma=0.99, max_grad_norm=10.0)
    assert stats.loss == pytest.approx(expected_loss, rel=1e-6)
    np.testing.assert_allclose(stats.td_error, (y - q).detach().numpy(), rtol=1e-6)
    assert stats.td_error.shape == (8,)
    for name, value in target.state_dict().items():
        torch.testing.assert_close(value, before_target[name])
    changed = [not torch.equal(v, before_online[k]) for k, v in online.state_dict().items()]
    assert all(changed)


def test_weighted_updates_move_toward_the_targets() -> None:
    torch.manual_seed(1)
    online = _Tiny()
    target = copy.deepcopy(online)
    batch = _batch(np.random.default_rng(1))._replace(terminal=np.ones(8, dtype=bool))
    opt = torch.optim.RMSprop(online.parameters(), lr=1e-2)
    first = ddqn_update(online, target, opt, batch, gamma=0.99).loss
    for _ in range(200):
        last = ddqn_update(online, target, opt, batch, gamma=0.99).loss
    assert last < 0.01 * first  # terminal targets Y = R are fixed: regression converges
