"""The G2RL trainer: K environments, batched epsilon-greedy actions, Double DQN with PER."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch: no busy-waiting pools

import copy
import platform
import shutil
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd
import torch
from torch import nn

from g2rl.config import G2RLConfig
from g2rl.ddqn import ddqn_update
from g2rl.network import G2RLNet, count_parameters
from g2rl.nstep import NStepBuffer
from g2rl.replay import PrioritizedReplay
from g2rl.symmetry import augment_batch

__all__ = [
    "CHECKPOINT",
    "CURVE_CSV",
    "CURVE_PARQUET",
    "EVAL_SEED_OFFSET",
    "POLICY",
    "POLICY_BEST",
    "REPLAY",
    "RESUME_MAY_CHANGE",
    "evaluate",
    "kept_policy_name",
    "linear_schedule",
    "load_policy",
    "select_actions",
    "train",
    "versions",
]

CHECKPOINT = "checkpoint.pt"
"""Everything but the replay: networks, optimizer, counters, config, versions, rng states."""
REPLAY = "replay.npz"
POLICY = "policy.pt"
"""The online network's weights and the config alone (small; ``torch.load(weights_only=True)``)."""
POLICY_BEST = "policy_best.pt"
"""The policy of the best greedy evaluation so far (highest success rate, then return)."""
CURVE_CSV = "learning_curve.csv"
CURVE_PARQUET = "learning_curve.parquet"

RESUME_MAY_CHANGE = frozenset(
    {
        "total_steps",
        "threads",
        "checkpoint_every",
        "log_every",
        "keep_policies",
        "eval_every",
        "eval_episodes",
        "extra",
    }
)
"""Settings a resumed run may change; any other difference from the checkpoint is an error."""

EVAL_SEED_OFFSET = 1_000_003
"""Evaluations during training use environments seeded ``config.seed + EVAL_SEED_OFFSET``:
maps, starts and goals the training episodes never see."""

_ACTION_STREAM = 1
_EVAL_STREAM = 2
_RECENT = 100  # episodes (and updates) behind the progress-bar averages


class VectorEnv(Protocol):
    """What the trainer needs of ``g2rl.env.TrainingEnv`` (see docs/g2rl.md)."""

    def reset(self) -> np.ndarray: ...

    def step(self, actions: np.ndarray) -> Any: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


EnvFactory = Callable[[G2RLConfig, int, int], VectorEnv]
"""``(config, seed, k) -> env``; the default builds ``g2rl.env.TrainingEnv``."""


def _training_env(config: G2RLConfig, seed: int, k: int) -> VectorEnv:
    from g2rl.env import TrainingEnv

    return TrainingEnv(config, seed, k)


def linear_schedule(start: float, end: float, duration: int, t: int) -> float:
    """``start`` moving linearly to ``end`` over ``duration`` steps, then ``end``."""
    if duration <= 0:
        return end
    return start + min(max(t / duration, 0.0), 1.0) * (end - start)


def versions() -> dict[str, str]:
    """Versions of the software a run used (stored in checkpoints)."""
    from mapfbench import __version__

    return {
        "mapfbench": str(__version__),
        "torch": str(torch.__version__),
        "numpy": str(np.__version__),
        "python": platform.python_version(),
    }


def select_actions(
    model: nn.Module, state: np.ndarray, epsilon: float, rng: np.random.Generator, n_actions: int
) -> np.ndarray:
    """Epsilon-greedy actions for a batch of states, greedy ones from one batched forward pass.

    Two draws per call whatever happens (K uniforms, K random actions), so the generator's
    stream does not depend on the network; only the states that exploit go through it.
    """
    k = state.shape[0]
    explore = rng.random(k) < epsilon
    actions = np.asarray(rng.integers(0, n_actions, size=k), dtype=np.int64)
    exploit = np.flatnonzero(~explore)
    if exploit.size:
        with torch.no_grad():
            q = model(torch.from_numpy(np.ascontiguousarray(state[exploit])))
        actions[exploit] = q.argmax(dim=1).numpy()
    return actions


def _write_curve(out_dir: Path, rows: list[dict[str, Any]]) -> None:
    frame = pd.DataFrame(rows)
    frame.to_csv(out_dir / CURVE_CSV, index=False)
    frame.to_parquet(out_dir / CURVE_PARQUET, index=False)


def kept_policy_name(step: int) -> str:
    """File name of the policy kept at ``step`` when ``keep_policies`` is set."""
    return f"policy-{step}.pt"


def _atomic_torch_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    tmp.replace(path)


def _check_resumable(saved: G2RLConfig, config: G2RLConfig) -> None:
    diff = sorted(
        name
        for name, value in config.to_dict().items()
        if name not in RESUME_MAY_CHANGE and saved.to_dict()[name] != value
    )
    if diff:
        raise ValueError(
            "cannot resume with settings that differ from the checkpoint's: " + ", ".join(diff)
        )


def train(
    config: G2RLConfig,
    out_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    env_factory: EnvFactory | None = None,
) -> Path:
    """Train G2RL's Q-network (sections "Local RL Planner", "Training and Testing").

    ``config.envs`` environments step together; one batched forward pass picks the actions of
    those that exploit. Steps are transitions summed over the environments: epsilon falls from
    ``eps_start`` to ``eps_end`` over ``eps_decay_steps`` of them (counted from the first step,
    the warm-up included), beta rises from ``per_beta_start`` to 1 over ``per_beta_steps``.
    The first ``warmup_steps`` transitions use random actions only and fill the replay; after
    them one Double DQN update on a prioritized batch of ``batch_size`` follows every
    ``train_every`` transitions, and the target network (a separate copy) takes the online
    weights every ``target_sync_every`` updates. The run stops at the first multiple of K at
    or past ``total_steps``.

    Writes to ``out_dir``: ``checkpoint.pt`` and ``replay.npz`` every ``checkpoint_every``
    steps and at the end, ``policy.pt`` (weights and config) with them, ``learning_curve.csv``
    and ``.parquet`` (a row every ``log_every`` steps). Every ``eval_every`` steps (at the next
    curve row) the greedy policy plays ``eval_episodes`` held-out episodes (environments seeded
    ``seed + EVAL_SEED_OFFSET``); the row gets ``eval_success_rate`` and ``eval_return`` and the
    best policy so far goes to ``policy_best.pt``. Evaluations draw on no generator of the
    training, so they do not change it.

    Parameters
    ----------
    config : G2RLConfig
        All settings; with ``resume`` it must equal the checkpoint's except for
        :data:`RESUME_MAY_CHANGE` (``total_steps`` to train further, for instance).
    out_dir : path
        Run directory (created).
    resume : bool
        Continue the run saved in ``out_dir`` exactly where its last checkpoint stopped: the
        networks, optimizer, replay, environments, counters and random generators are restored,
        so training N steps and training N/2 then resuming to N give the same weights.
    progress : bool
        Show a tqdm progress bar (steps/s, epsilon, recent return, success rate, loss).
    env_factory : callable, optional
        ``(config, seed, k) -> env`` with the ``TrainingEnv`` interface (for tests).

    Returns
    -------
    pathlib.Path
        The checkpoint file.

    Raises
    ------
    FileNotFoundError
        ``resume`` without a checkpoint in ``out_dir``.
    FileExistsError
        A checkpoint already in ``out_dir`` without ``resume``.
    ValueError
        Resuming with changed settings.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    ckpt_path = out_dir / CHECKPOINT
    if resume and not ckpt_path.exists():
        raise FileNotFoundError(f"{ckpt_path}: no checkpoint to resume from")
    if not resume and ckpt_path.exists():
        raise FileExistsError(f"{ckpt_path}: a run is already there (resume it, or pick a new dir)")
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.threads)
    make_env = env_factory or _training_env

    # -- the learner -------------------------------------------------------------------------
    torch.manual_seed(config.seed)
    online = G2RLNet(config)
    if config.init_from and not resume:
        online.load_state_dict(_initial_weights(config))
    target = copy.deepcopy(online)  # theta-: its own tensors, synced on a schedule
    target.requires_grad_(False)
    optimizer = torch.optim.RMSprop(online.parameters(), lr=config.learning_rate)
    replay = PrioritizedReplay.from_config(config)
    nstep = NStepBuffer(config.envs, config.n_step, config.gamma)
    rng = np.random.default_rng([config.seed, _ACTION_STREAM])  # actions and replay sampling
    env = make_env(config, config.seed, config.envs)
    k = config.envs

    step = updates = credit = episodes = 0
    eval_mark = 0  # step // eval_every at the last evaluation
    wall = 0.0
    rows: list[dict[str, Any]] = []
    window: list[dict[str, Any]] = []  # episodes that ended since the last curve row
    window_losses: list[float] = []
    recent: deque[tuple[float, bool]] = deque(maxlen=_RECENT)
    recent_losses: deque[float] = deque(maxlen=_RECENT)
    best_eval: tuple[float, float] | None = None  # (success rate, mean return) of policy_best

    if resume:
        ckpt = torch.load(ckpt_path, weights_only=False)
        _check_resumable(G2RLConfig.from_dict(ckpt["config"]), config)
        online.load_state_dict(ckpt["model"])
        target.load_state_dict(ckpt["target"])
        optimizer.load_state_dict(ckpt["optimizer"])
        replay.load(out_dir / REPLAY)
        nstep.load_state_dict(ckpt["nstep"])
        if (len(replay), replay.pos) != (ckpt["replay"]["count"], ckpt["replay"]["pos"]):
            raise ValueError(f"{out_dir / REPLAY} does not belong to {ckpt_path}")
        rng.bit_generator.state = ckpt["rng"]
        torch.set_rng_state(ckpt["torch_rng"])
        env.load_state_dict(ckpt["env"])
        state = ckpt["env_state"]
        counters = ckpt["counters"]
        step, updates, credit = counters["step"], counters["updates"], counters["credit"]
        episodes, wall = counters["episodes"], counters["wall"]
        eval_mark = counters["eval_mark"]
        rows, window, window_losses = ckpt["curve"], ckpt["window"], ckpt["window_losses"]
        recent.extend(ckpt["recent"])
        recent_losses.extend(ckpt["recent_losses"])
        best_eval = ckpt["best_eval"]
    else:
        state = env.reset()
        if progress:
            print(f"G2RL network: {count_parameters(online):,} parameters", file=sys.stderr)

    def save() -> None:
        replay.save(out_dir / REPLAY)  # first: the checkpoint names the replay it matches
        common = {"config": config.to_dict(), "versions": versions(), "step": step}
        _atomic_torch_save({"model": online.state_dict(), **common}, out_dir / POLICY)
        if config.keep_policies:  # a copy of the file just written, not a second save
            shutil.copyfile(out_dir / POLICY, out_dir / kept_policy_name(step))
        _atomic_torch_save(
            {
                **common,
                "model": online.state_dict(),
                "target": target.state_dict(),
                "optimizer": optimizer.state_dict(),
                "counters": {
                    "step": step,
                    "updates": updates,
                    "credit": credit,
                    "episodes": episodes,
                    "wall": wall,
                    "eval_mark": eval_mark,
                },
                "rng": rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "env": env.state_dict(),
                "env_state": state,
                "replay": {"count": len(replay), "pos": replay.pos},
                "nstep": nstep.state_dict(),
                "curve": rows,
                "window": window,
                "window_losses": window_losses,
                "recent": list(recent),
                "recent_losses": list(recent_losses),
                "best_eval": best_eval,
            },
            ckpt_path,
        )

    # -- the loop ----------------------------------------------------------------------------
    bar = tqdm(
        total=config.total_steps,
        initial=min(step, config.total_steps),
        unit="step",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
        smoothing=0.05,
    )
    last_row_time, last_row_step = time.perf_counter(), step
    last_postfix = 0.0
    while step < config.total_steps:
        tick = time.perf_counter()
        epsilon = linear_schedule(config.eps_start, config.eps_end, config.eps_decay_steps, step)
        if step < config.warmup_steps and not config.init_from:
            epsilon = 1.0  # the warm-up explores at random
        actions = select_actions(online, state, epsilon, rng, config.n_actions)
        out = env.step(actions)
        terminal = out.terminal
        if config.terminal_on_lost_guidance and out.episodes:
            terminal = terminal.copy()
            for ep in out.episodes:
                if ep.get("end") == "guidance":
                    terminal[ep["env"]] = True
        ready = nstep.push(state, actions, out.reward, out.next_state, terminal, out.done)
        if len(ready.action):
            replay.add(
                ready.state,
                ready.action,
                ready.reward,
                ready.next_state,
                ready.terminal,
                ready.horizon,
            )
        state = out.state
        prev_step, step = step, step + k
        for ep in out.episodes:
            episodes += 1
            window.append(dict(ep))
            recent.append((float(ep.get("return", np.nan)), bool(ep.get("success", False))))

        # credit only the transitions after the warm-up (once the replay holds a batch)
        if step > config.warmup_steps and len(replay) >= config.batch_size:
            credit += step - max(prev_step, config.warmup_steps)
            beta = linear_schedule(config.per_beta_start, 1.0, config.per_beta_steps, step)
            while credit >= config.train_every:
                credit -= config.train_every
                batch = replay.sample(config.batch_size, beta, rng)
                if config.augment_symmetry:
                    batch = augment_batch(batch, rng, config.augment_transpose)
                stats = ddqn_update(
                    online, target, optimizer, batch, config.gamma, config.max_grad_norm
                )
                replay.update_priorities(batch.idx, stats.td_error)
                updates += 1
                if updates % config.target_sync_every == 0:
                    target.load_state_dict(online.state_dict())
                window_losses.append(stats.loss)
                recent_losses.append(stats.loss)
        wall += time.perf_counter() - tick

        if step // config.log_every > prev_step // config.log_every or step >= config.total_steps:
            now = time.perf_counter()
            returns = [float(ep.get("return", np.nan)) for ep in window]
            rows.append(
                {
                    "step": step,
                    "updates": updates,
                    "episodes": episodes,
                    "epsilon": epsilon,
                    "beta": linear_schedule(
                        config.per_beta_start, 1.0, config.per_beta_steps, step
                    ),
                    "window_episodes": len(window),
                    "mean_return": float(np.mean(returns)) if returns else np.nan,
                    "success_rate": (
                        float(np.mean([bool(ep.get("success", False)) for ep in window]))
                        if window
                        else np.nan
                    ),
                    "mean_length": (
                        float(np.mean([ep.get("length", np.nan) for ep in window]))
                        if window
                        else np.nan
                    ),
                    "loss": float(np.mean(window_losses)) if window_losses else np.nan,
                    "steps_per_s": (step - last_row_step) / max(now - last_row_time, 1e-9),
                    "wall_s": wall,
                }
            )
            window, window_losses = [], []
            if config.eval_every > 0 and step // config.eval_every > eval_mark:
                eval_mark = step // config.eval_every
                result = evaluate(
                    online,
                    config,
                    seed=config.seed + EVAL_SEED_OFFSET,
                    episodes=config.eval_episodes,
                    env_factory=make_env,
                )
                rows[-1]["eval_success_rate"] = result["success_rate"]
                rows[-1]["eval_return"] = result["mean_return"]
                score = (result["success_rate"], result["mean_return"])
                if best_eval is None or score > best_eval:
                    best_eval = score
                    _atomic_torch_save(
                        {
                            "model": online.state_dict(),
                            "config": config.to_dict(),
                            "versions": versions(),
                            "step": step,
                            "eval": result,
                        },
                        out_dir / POLICY_BEST,
                    )
            last_row_time, last_row_step = time.perf_counter(), step
            _write_curve(out_dir, rows)
        if (
            step // config.checkpoint_every > prev_step // config.checkpoint_every
            or step >= config.total_steps
        ):
            save()

        bar.update(step - prev_step)
        if progress and tick - last_postfix > 0.5:
            last_postfix = tick
            bar.set_postfix(
                eps=f"{epsilon:.3f}",
                ret=f"{np.mean([r for r, _ in recent]):.2f}" if recent else "-",
                succ=f"{np.mean([s for _, s in recent]):.2f}" if recent else "-",
                loss=f"{np.mean(recent_losses):.4f}" if recent_losses else "-",
                refresh=False,
            )
    bar.close()
    return ckpt_path


def _initial_weights(config: G2RLConfig) -> dict[str, torch.Tensor]:
    """The weights of ``config.init_from``, checked against ``config``'s network."""
    from g2rl.solver import load_checkpoint

    path = Path(config.init_from)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: init_from names no policy file")
    model, saved = load_checkpoint(str(path))  # a CheckpointError (ValueError) names the file
    shape = ("fov", "input_frames", "conv_channels", "lstm_units", "fc_units", "n_actions")
    diff = [n for n in shape if getattr(saved, n) != getattr(config, n)]
    if diff:
        raise ValueError(f"{path}: a network of other {', '.join(diff)} than this run's")
    return model.state_dict()


def load_policy(path: str | Path) -> tuple[G2RLNet, G2RLConfig]:
    """The trained network (in eval mode) and its config from a run dir, policy.pt or checkpoint."""
    path = Path(path)
    if path.is_dir():
        path = path / POLICY if (path / POLICY).exists() else path / CHECKPOINT
    data = torch.load(path, weights_only=path.name != CHECKPOINT)
    config = G2RLConfig.from_dict(data["config"])
    model = G2RLNet(config)
    model.load_state_dict(data["model"])
    return model.eval(), config


def evaluate(
    model: nn.Module,
    config: G2RLConfig,
    *,
    seed: int,
    episodes: int,
    epsilon: float = 0.0,
    envs: int | None = None,
    env_factory: EnvFactory | None = None,
) -> dict[str, float]:
    """Play ``episodes`` training episodes epsilon-greedily (epsilon 0: greedy, 1: random).

    Episodes are split evenly over ``envs`` environments (default ``min(config.envs,
    episodes)``) and each environment counts only its first share, so short (successful)
    episodes are not over-represented. A success is an episode that ends at the goal.

    Returns
    -------
    dict
        ``episodes``, ``success_rate``, ``mean_return``, ``mean_length``.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    k = envs or min(config.envs, episodes)
    if config.near_goal_share:  # held-out episodes follow the paper's rule
        config = config.replace(near_goal_share=0.0)
    env = (env_factory or _training_env)(config, seed, k)
    rng = np.random.default_rng([seed, _EVAL_STREAM])
    quota = np.full(k, episodes // k) + (np.arange(k) < episodes % k)
    done_count = np.zeros(k, dtype=np.int64)
    ret = np.zeros(k)
    length = np.zeros(k, dtype=np.int64)
    results: list[tuple[float, bool, int]] = []
    state = env.reset()
    was_training = model.training
    model.eval()
    while np.any(done_count < quota):
        actions = select_actions(model, state, epsilon, rng, config.n_actions)
        out = env.step(actions)
        ret += out.reward
        length += 1
        for i in np.flatnonzero(out.done):
            if done_count[i] < quota[i]:
                results.append((float(ret[i]), bool(out.terminal[i]), int(length[i])))
                done_count[i] += 1
            ret[i], length[i] = 0.0, 0
        state = out.state
    model.train(was_training)
    return {
        "episodes": float(len(results)),
        "success_rate": float(np.mean([s for _, s, _ in results])),
        "mean_return": float(np.mean([r for r, _, _ in results])),
        "mean_length": float(np.mean([n for _, _, n in results])),
    }
