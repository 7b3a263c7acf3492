"""G2RL as a mapfbench policy: global guidance, local frames, one batched greedy forward a step."""

from __future__ import annotations

import functools
import os
import pickle
import zipfile
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from g2rl.config import G2RLConfig
from g2rl.guidance import global_guidance
from g2rl.observation import FrameHistory, frames_from_observation
from g2rl.reward import GuidanceProgress, goal_reward
from g2rl.symmetry import N_SYMMETRIES, transform_actions, transform_states
from mapfbench.errors import NoPathError
from mapfbench.grid import ACTIONS, IDLE, MOVES
from mapfbench.observation import EMPTY, Observation
from mapfbench.problem import Problem
from mapfbench.replay import GuidanceEvent, encode_run_guidance
from mapfbench.search import astar
from mapfbench.solvers import Policy

if TYPE_CHECKING:
    from g2rl.network import G2RLNet

__all__ = ["CheckpointError", "G2RLNaivePolicy", "G2RLPolicy", "load_checkpoint", "shipped"]

CHECKPOINT_PACKAGE = "g2rl.checkpoints"


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable or made for another network."""


def shipped(name: str) -> Path:
    """Path of a checkpoint shipped in the package (``g2rl/checkpoints/NAME``)."""
    return Path(str(files(CHECKPOINT_PACKAGE).joinpath(name)))


@functools.lru_cache(maxsize=4)
def load_checkpoint(path: str, device: str = "cpu") -> tuple[G2RLNet, G2RLConfig]:
    """The network (eval mode, on ``device``) and config of a ``policy.pt``-style checkpoint.

    Accepts what ``g2rl train`` writes (``policy.pt``, ``policy_best.pt``, ``checkpoint.pt`` or
    a run directory) and the half-precision files shipped in ``g2rl/checkpoints``.
    Cached per process, so the jobs of one worker share one model.

    Raises
    ------
    CheckpointError
        Naming the file and what was wrong: missing, truncated or not a checkpoint, or
        weights whose shapes do not fit the network its config describes.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import torch

    from g2rl.network import G2RLNet
    from g2rl.train import CHECKPOINT, POLICY

    p = Path(path)
    if p.is_dir():
        p = p / POLICY if (p / POLICY).exists() else p / CHECKPOINT
    if not p.is_file():
        raise CheckpointError(f"{p}: G2RL checkpoint not found")
    try:
        data = torch.load(p, map_location="cpu", weights_only=p.name != CHECKPOINT)
    except (
        RuntimeError,
        EOFError,
        OSError,
        zipfile.BadZipFile,
        ValueError,
        pickle.UnpicklingError,
    ) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"{p}: not a readable G2RL checkpoint (truncated?): {msg}") from None
    if not isinstance(data, dict) or "model" not in data or "config" not in data:
        raise CheckpointError(f"{p}: expected a dict with 'model' and 'config' (a g2rl train file)")
    try:
        config = G2RLConfig.from_dict(dict(data["config"]))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{p}: bad config in checkpoint: {exc}") from None
    model = G2RLNet(config)
    expected = model.state_dict()
    state = data["model"]
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    wrong = [
        f"{k}: file {tuple(state[k].shape)}, network {tuple(v.shape)}"
        for k, v in expected.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    if missing or extra or wrong:
        detail = "; ".join(
            [
                *wrong[:3],
                *(f"missing {k}" for k in missing[:3]),
                *(f"unexpected {k}" for k in extra[:3]),
            ]
        )
        raise CheckpointError(
            f"{p}: weights do not fit the network of its config (fov {config.fov}, "
            f"{config.input_frames} frames, conv {config.conv_channels}, LSTM "
            f"{config.lstm_units}, FC {config.fc_units}): {detail}"
        )
    model.load_state_dict({k: v.float() for k, v in state.items()})
    return model.to(device).eval(), config


class G2RLPolicy(Policy):
    """G2RL (Wang et al.): each robot follows its global guidance with the trained local planner.

    Paper, sections "RL-Enhanced Hierarchical Path Planning" and "Application to Reactive
    Multi-Robot Path Planning": every robot computes its global guidance once with A* (ties
    broken at random, seeded), keeps the history of its last N_t observation frames and its
    remaining guidance, and picks the greedy action of the Q-network (a robot standing on
    its goal waits there, which only matters with ``at_goal = "stay"``). All robots share one
    network and one batched forward pass per step; each treats the others as dynamic
    obstacles, with no communication. Observability is local: the checkpoint's field of view.

    Parameters
    ----------
    checkpoint : str
        A checkpoint file or ``g2rl train`` run directory; empty for the one shipped with the
        package.
    threads : int
        Torch intra-op threads. 1 suits ``mapfbench run --jobs 2`` on two cores.
    device : str
        ``cpu``, or ``cuda`` where a GPU is present.
    seed : int
        Mixed into the instance's solver stream for the guidance's tie-breaking.
    backoff : float
        Probability that a robot whose last move was rolled back waits one step instead of
        taking its greedy action (default 0.5, as the re-planning and ORCA baselines). A robot
        and a dynamic obstacle entering one free cell together are both rolled back (DESIGN
        section 2), the obstacle mostly retries, and a greedy robot sees the same frames and
        retries too; two G2RL robots do the same to each other. 0 is plain greedy execution,
        the paper's rule (docs/g2rl.md, "Executing the policy").
    epsilon : float
        Probability that a robot takes a uniformly random action instead of its greedy one
        (default 0: greedy, the paper's rule; DQN evaluations often use 0.05, Mnih et al.
        2015). A random step breaks the two-state loops a deterministic greedy policy can
        fall into where its Q-values nearly tie (docs/g2rl.md, "The sixth round").
    reguide : bool
        When no remaining guidance cell is in a robot's field of view, compute its guidance
        again with A* from where it stands (default True, a departure: the paper computes
        the guidance once and says nothing of a robot that loses it; its training episodes
        end in that state, so the network has never acted in it; docs/g2rl.md, "The seventh
        round"). False is the paper's rule. ``stat_lost_steps`` counts the robot-steps
        without guidance in view, ``stat_reguided`` the new guidance computed.
    loop_escape : float
        Probability that a robot caught in a loop takes its best action that does not
        re-enter one of the last ``loop_memory`` cells it stood on (Idle allowed) instead
        of its greedy move (default 0.5, a departure; 0 is the paper's rule). A robot is
        caught when it stands on one of those cells again and its greedy move enters one of
        them: ``lrlr`` (waits in between or not) or a walk round a 2x2 square. Two robots
        meeting head-on in a two-wide aisle see mirror images of one situation, and a
        deterministic greedy policy steps both aside into the same lane and back for ever;
        no move is rolled back, so ``backoff`` never fires. A random escape breaks the
        symmetry, as backing off does for collisions (docs/g2rl.md, "The eighth round").
        ``stat_loop_escapes`` counts the escapes.
    loop_memory : int
        Cells a robot remembers for ``loop_escape``, counted in moves, not steps (default
        4: a two-cell loop is caught at its third move, a four-cell one at its fifth).
    loop_wait : int
        A robot that has waited at each of its last ``loop_wait`` steps is caught too
        (default 10; 0 never): with probability ``loop_escape`` it takes its best move into
        a free cell instead of waiting again. Two robots standing diagonally beside one cell
        that both need see mirror images of one situation and wait for each other for ever
        (docs/g2rl.md, "The ninth round"). ``stat_wait_escapes`` counts those moves.
    stall_reguide : int
        Steps without collecting a guidance cell after which a robot gets new guidance:
        a shortest path from where it stands that avoids the cells where it sees dynamic
        obstacles and other robots now (the static shortest path when they leave none);
        default 7, 0 never (the paper's rule). A departure: the paper's guidance is fixed,
        and a robot behind a queue of obstacles, or in a pocket beside guidance it cannot
        reach, waits there (docs/g2rl.md, "The ninth round"). ``stat_stall_reguided``
        counts the new guidance.
    exact_goal_value : bool
        Value the move onto a neighbouring goal cell, where the robot sees no entity, by
        its exact return instead of the network's estimate (default True, a departure;
        False is the paper's rule): the reward for reaching the goal, ``r1 + N_e x r3``
        with N_e the remaining guidance (``naive_on_path`` for a naive-reward
        checkpoint). That step ends the episode, so its value is its reward, with nothing
        to bootstrap; the network's estimate is its least trained, and in cluttered views
        it ranks the move below waiting (docs/g2rl.md, "The sixth round" and "The ninth
        round"). The other actions keep their estimates.
    symmetries : int
        8 (default), 4 or 1 (the paper's rule): the Q-values are the mean of the network's
        values for the state turned by each of the 8 symmetries of the square grid
        (rotations and reflections about the robot), or by the 4 that keep rows and columns
        apart (the reflections), each mapped back to the robot's own actions (test-time
        augmentation, a departure). The world has these symmetries, and ``g2rl.pt`` was
        fine-tuned on turned transitions (``augment_symmetry``), so every turned view asks
        the network the same question; the mean averages out part of its estimates' noise,
        which decides the greedy action where the values are close (docs/g2rl.md, "The
        tenth round"). It costs ``symmetries`` times the forward pass: about 8 ms a step for
        one robot, but 1 s for 128 robots on one core, so the multi-robot suite runs
        ``g2rl:symmetries=1``.
    """

    observability: ClassVar = "local"
    shipped_name: ClassVar[str] = "g2rl.pt"

    def __init__(
        self,
        *,
        checkpoint: str = "",
        threads: int = 1,
        device: str = "cpu",
        seed: int = 0,
        backoff: float = 0.5,
        epsilon: float = 0.0,
        reguide: bool = True,
        loop_escape: float = 0.5,
        loop_memory: int = 4,
        loop_wait: int = 10,
        stall_reguide: int = 7,
        exact_goal_value: bool = True,
        symmetries: int = 8,
    ) -> None:
        if not 0.0 <= backoff < 1.0:
            raise ValueError(f"backoff must be in [0, 1), got {backoff!r}")
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon!r}")
        if not 0.0 <= loop_escape <= 1.0:
            raise ValueError(f"loop_escape must be in [0, 1], got {loop_escape!r}")
        if loop_memory < 2:
            raise ValueError(f"loop_memory must be >= 2, got {loop_memory}")
        if loop_wait < 0:
            raise ValueError(f"loop_wait must be >= 0, got {loop_wait}")
        if stall_reguide < 0:
            raise ValueError(f"stall_reguide must be >= 0, got {stall_reguide}")
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        if symmetries not in (1, 4, N_SYMMETRIES):
            raise ValueError(f"symmetries must be 1, 4 or 8, got {symmetries!r}")
        if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
            raise ValueError(f"device must be 'cpu' or 'cuda[:N]', got {device!r}")
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        import torch

        if device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError("device 'cuda' asked for, but torch sees no GPU")
        torch.set_num_threads(threads)
        path = checkpoint or str(shipped(self.shipped_name))
        self.model, self.config = load_checkpoint(path, device)
        self.device = device
        self.seed = seed
        self.backoff = float(backoff)
        self.epsilon = float(epsilon)
        self.reguide = bool(reguide)
        self.loop_escape = float(loop_escape)
        self.loop_memory = int(loop_memory)
        self.loop_wait = int(loop_wait)
        self.stall_reguide = int(stall_reguide)
        self.exact_goal_value = bool(exact_goal_value)
        # codes of g2rl.symmetry: bit 0 transposes, so the even codes are the reflections
        step = 2 if symmetries == 4 else 1
        self._symmetries = list(range(0, step * symmetries, step))
        self._symmetry_actions = [
            transform_actions(np.arange(len(ACTIONS)), c) for c in self._symmetries
        ]
        self.radius: int = self.config.radius
        self._torch = torch

    def reset(self, problem: Problem) -> None:
        n = problem.num_agents
        grid = problem.grid
        stream = [int(self.seed) & 0xFFFFFFFF, *_stream(problem)]
        rng = np.random.default_rng(stream)
        # a second generator, so that backing off never changes the guidance's tie-breaking
        self._backoff_rng = np.random.default_rng([*stream, 1])
        self._epsilon_rng = np.random.default_rng([*stream, 2])
        self._loop_rng = np.random.default_rng([*stream, 3])
        self._wait_rng = np.random.default_rng([*stream, 4])
        self._waits = np.zeros(n, dtype=np.int64)  # consecutive steps each robot waited
        self.wait_escapes = 0
        # the last cells each robot stood on, one entry per move, most recent first; the
        # start fills it until the robot has moved
        starts = np.asarray(problem.starts, dtype=np.int64)
        self._trail = np.repeat(starts[:, None, :], self.loop_memory, axis=1)
        self.loop_escapes = 0
        self.random_actions = 0
        self._last_cell = np.array(problem.starts, dtype=np.int64, copy=True)
        self._last_action = np.full(n, IDLE, dtype=np.int64)
        self.backoff_waits = 0
        self.lost_steps = 0
        self.reguided = 0
        self.stall_reguided = 0
        self._progress_t = np.zeros(n, dtype=np.int64)  # last step with guidance collected
        self.progress = GuidanceProgress(n, grid.shape, self.config.radius)
        self.history = FrameHistory(n, self.config)
        self.stuck = np.zeros(n, dtype=bool)  # goal unreachable on the static map: idle
        paths = []
        dist = grid.distance_maps(problem.goals) if n else None
        for i in range(n):
            start, goal = tuple(problem.starts[i]), tuple(problem.goals[i])
            try:
                assert dist is not None
                paths.append(global_guidance(grid, start, goal, rng, distance_to_goal=dist[i]))
            except NoPathError:
                self.stuck[i] = True
                paths.append(np.asarray([start], dtype=np.int64))
        self.progress.reset(np.arange(n), paths)
        self._events: dict[int, list[GuidanceEvent]] = {i: [(0, paths[i][1:])] for i in range(n)}
        self._grid, self._dist, self._guidance_rng = grid, dist, rng

    def act(self, obs: Observation) -> np.ndarray:
        actions = np.full(obs.num_agents, IDLE, dtype=np.int64)
        # A robot on its goal has collected all its guidance and waits there (at_goal =
        # "stay"; in "disappear" mode it has left the world already).
        at_goal = (obs.positions == obs.goals).all(axis=1)
        idx = np.flatnonzero(obs.active & ~self.stuck & ~at_goal)
        if len(idx) == 0:
            return actions
        removed = self.progress.advance(obs.positions[idx], idx)
        for i, k in zip(idx[removed > 0].tolist(), removed[removed > 0].tolist(), strict=True):
            self._events[i].append((obs.t, int(k)))
        self._progress_t[idx[removed > 0]] = obs.t
        guide = self.progress.window(obs.positions[idx], idx)
        lost = np.flatnonzero(~guide.any(axis=(1, 2)))  # rows of idx with no guidance in view
        self.lost_steps += len(lost)
        if self.reguide and len(lost):
            self._guide_again(idx[lost], obs)
            guide[lost] = self.progress.window(obs.positions[idx[lost]], idx[lost])
            self._progress_t[idx[lost]] = obs.t
        if self.stall_reguide > 0:
            stalled = np.flatnonzero(obs.t - self._progress_t[idx] >= self.stall_reguide)
            if len(stalled):
                self._guide_around(idx[stalled], obs)
                guide[stalled] = self.progress.window(obs.positions[idx[stalled]], idx[stalled])
                self._progress_t[idx[stalled]] = obs.t
        self.history.push(frames_from_observation(obs, self.progress, idx, guide), idx)
        values = self._q_values(self.history.state(idx))
        if self.exact_goal_value:
            self._value_goal_moves(idx, obs, values)
        chosen = values.argmax(axis=1)
        if self.epsilon > 0.0:
            pick = np.flatnonzero(self._epsilon_rng.random(len(idx)) < self.epsilon)
            chosen[pick] = self._epsilon_rng.integers(0, len(ACTIONS), len(pick))
            self.random_actions += len(pick)
        if self.backoff > 0.0:
            # a robot that chose a move and is still where it was has been rolled back
            rolled = (self._last_action[idx] != IDLE) & (
                obs.positions[idx] == self._last_cell[idx]
            ).all(axis=1)
            who = np.flatnonzero(rolled)
            if len(who):
                wait = who[self._backoff_rng.random(len(who)) < self.backoff]
                chosen[wait] = IDLE
                self.backoff_waits += len(wait)
        if self.loop_escape > 0.0:
            self._escape_loops(idx, obs.positions[idx], values, chosen)
            if self.loop_wait > 0:
                self._escape_waits(idx, obs.positions[idx], values, chosen)
        self._waits[idx] = np.where(chosen == IDLE, self._waits[idx] + 1, 0)
        actions[idx] = chosen
        self._last_action[idx] = chosen
        self._last_cell[idx] = obs.positions[idx]
        # a wait or a rolled-back move adds nothing: the trail remembers moves, not steps
        moved = idx[(obs.positions[idx] != self._trail[idx, 0]).any(axis=1)]
        self._trail[moved, 1:] = self._trail[moved, :-1]
        self._trail[moved, 0] = obs.positions[moved]
        return actions

    def _q_values(self, state: np.ndarray) -> np.ndarray:
        """Q-values ``(B, actions)`` of the states, averaged over ``symmetries`` turns."""
        k = len(self._symmetries)
        batch = (
            state
            if k == 1
            else np.concatenate([transform_states(state, c) for c in self._symmetries])
        )
        with self._torch.inference_mode():
            q = self.model(self._torch.from_numpy(batch).to(self.device)).cpu().numpy()
        if k == 1:
            return q
        # in the world turned by code c, action a of the robot is action table[a]
        turned = q.reshape(k, len(state), q.shape[1])
        return np.mean([turned[j][:, t] for j, t in enumerate(self._symmetry_actions)], axis=0)

    def _value_goal_moves(self, idx: np.ndarray, obs: Observation, values: np.ndarray) -> None:
        """Put the exact return on the moves onto free neighbouring goals, in place."""
        offset = obs.goals[idx] - obs.positions[idx]
        near = np.flatnonzero(np.abs(offset).sum(axis=1) == 1)
        if not len(near):
            return
        r = self.radius
        views = obs.windows(idx[near], r)
        on_goal = views[np.arange(len(near)), r + offset[near, 0], r + offset[near, 1]]
        rows = near[on_goal == EMPTY]
        action = (offset[rows, None, :] == MOVES[None, :IDLE]).all(axis=2).argmax(axis=1)
        values[rows, action] = goal_reward(self.config, self.progress.remaining[idx[rows]])

    def _escape_loops(
        self, idx: np.ndarray, here: np.ndarray, q: np.ndarray, chosen: np.ndarray
    ) -> None:
        """Turn some greedy moves of robots caught in a loop (``loop_escape``), in place."""
        trail = self._trail[idx]  # (m, memory, 2)
        same = (trail == here[:, None]).all(axis=2)
        # back on a cell it left (the start stays in the trail until the robot has moved)
        stayed = np.cumprod(same, axis=1).astype(bool)
        back = (same & ~stayed).any(axis=1)
        targets = here[:, None, :] + MOVES[None, :IDLE]  # (m, 4, 2): the four moves
        seen = (targets[:, :, None, :] == trail[:, None, :, :]).all(axis=3).any(axis=2)
        moving = chosen != IDLE
        caught = np.flatnonzero(back & moving & seen[np.arange(len(idx)), np.minimum(chosen, 3)])
        if not len(caught):
            return
        escape = caught[self._loop_rng.random(len(caught)) < self.loop_escape]
        values = q[escape].copy()
        values[:, :IDLE][seen[escape]] = -np.inf
        chosen[escape] = values.argmax(axis=1)
        self.loop_escapes += len(escape)

    def _escape_waits(
        self, idx: np.ndarray, here: np.ndarray, q: np.ndarray, chosen: np.ndarray
    ) -> None:
        """Turn some waits of robots that have waited ``loop_wait`` steps into moves."""
        caught = np.flatnonzero((chosen == IDLE) & (self._waits[idx] >= self.loop_wait))
        if not len(caught):
            return
        escape = caught[self._wait_rng.random(len(caught)) < self.loop_escape]
        if not len(escape):
            return
        cells = here[escape, 0] * self._grid.width + here[escape, 1]
        free = self._grid.neighbor_table[cells] >= 0  # (k, 4): moves that can happen
        values = np.where(free, q[escape, :IDLE], -np.inf)
        movable = free.any(axis=1)
        chosen[escape[movable]] = values[movable].argmax(axis=1)
        self.wait_escapes += int(movable.sum())

    def _guide_again(self, robots: np.ndarray, obs: Observation) -> None:
        """New A* guidance for ``robots`` from where they stand (``reguide``)."""
        assert self._dist is not None  # robots exist, so the distance maps do
        paths = [
            global_guidance(
                self._grid,
                tuple(obs.positions[i]),
                tuple(obs.goals[i]),
                self._guidance_rng,
                distance_to_goal=self._dist[i],
            )
            for i in robots.tolist()
        ]
        self._give_guidance(robots, paths, obs.t)
        self.reguided += len(robots)

    def _guide_around(self, robots: np.ndarray, obs: Observation) -> None:
        """New guidance for stalled ``robots`` around what they see (``stall_reguide``)."""
        assert self._dist is not None
        paths: list[np.ndarray] = []
        for i in robots.tolist():
            here = (int(obs.positions[i, 0]), int(obs.positions[i, 1]))
            goal = (int(obs.goals[i, 0]), int(obs.goals[i, 1]))
            seen = obs.visible_entities(i, self.radius)
            blocked = np.zeros(self._grid.shape, dtype=bool)
            blocked[seen[:, 1], seen[:, 2]] = True
            try:
                cells = astar(
                    self._grid,
                    here,
                    goal,
                    blocked=blocked,
                    heuristic=self._dist[i],
                    rng=self._guidance_rng,
                )
                paths.append(np.asarray(cells, dtype=np.int64).reshape(-1, 2))
            except NoPathError:  # boxed in, or an entity on the goal: the static path
                paths.append(
                    global_guidance(
                        self._grid, here, goal, self._guidance_rng, distance_to_goal=self._dist[i]
                    )
                )
        self._give_guidance(robots, paths, obs.t)
        self.stall_reguided += len(robots)

    def _give_guidance(self, robots: np.ndarray, paths: list[np.ndarray], t: int) -> None:
        """Replace the guidance of ``robots`` at step ``t``, recorded for render."""
        self.progress.reset(robots, paths)
        for i, path in zip(robots.tolist(), paths, strict=True):
            self._events[i].append((t, path[1:]))

    def stats(self) -> dict[str, float | int | str]:
        """The guidance of every robot, for ``mapfbench render`` (``stat_guidance``),
        ``backoff_waits`` (steps a rolled-back robot waited instead of acting greedily),
        ``random_actions`` (``epsilon``), ``lost_steps`` (robot-steps with no guidance in
        view), ``reguided``, ``loop_escapes``, ``wait_escapes`` and ``stall_reguided``."""
        if not hasattr(self, "_events"):
            return {}
        return {
            "guidance": encode_run_guidance(self._events),
            "backoff_waits": self.backoff_waits,
            "random_actions": self.random_actions,
            "lost_steps": self.lost_steps,
            "reguided": self.reguided,
            "loop_escapes": self.loop_escapes,
            "wait_escapes": self.wait_escapes,
            "stall_reguided": self.stall_reguided,
        }


class G2RLNaivePolicy(G2RLPolicy):
    """G2RL's network trained with the paper's naive reward (section "Single-Robot Path Planning
    Results"): the same policy, a checkpoint that strictly follows the guidance."""

    shipped_name: ClassVar[str] = "g2rl-naive.pt"


def _stream(problem: Problem) -> list[int]:
    # the instance's "solver" stream, as every mapfbench solver draws from it
    return [int(x) for x in problem.rng("solver").integers(0, 2**32, size=2, dtype=np.uint64)]
