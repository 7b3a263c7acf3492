"""The G2RL training environment: K single-robot episodes on the paper's maps, stepped together."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from g2rl.config import G2RLConfig
from g2rl.guidance import global_guidance
from g2rl.observation import FRAME_CHANNELS, FrameHistory, encode_frames, local_windows
from g2rl.reward import DISTANCE_METRICS, GuidanceProgress, step_reward
from mapfbench.dynamic import DynamicObstacles
from mapfbench.generators import generate_map
from mapfbench.grid import Grid
from mapfbench.problem import Problem, stream_rng
from mapfbench.sim import Simulator

__all__ = ["NE_MODES", "EnvStep", "TrainingEnv"]

NE_MODES = ("guidance", "removed", "episode")
"""Meanings of N_e in N_m = episode_base_steps + episode_steps_per_ne x N_e (docs/g2rl.md):
``guidance``: the episode's guidance length L (the cells the robot can collect);
``removed``: the guidance cells collected so far in the episode (a budget that grows with
progress); ``episode``: the index of the episode in its environment (a curriculum)."""

_STATE_FORMAT = "g2rl.TrainingEnv/1"
_ROBOT = 0  # entity id of the robot in its single-robot world


@dataclass(frozen=True)
class EnvStep:
    """What :meth:`TrainingEnv.step` returns for the K environments."""

    next_state: np.ndarray
    """(K, input_frames, fov, fov, 4) uint8: S' of the transition just made."""
    frame: np.ndarray
    """(K, fov, fov, 4) uint8: the newest frame (``S' = next_state(S, frame, n_t)``)."""
    reward: np.ndarray
    """(K,) float32."""
    terminal: np.ndarray
    """(K,) bool: the robot reached its goal (the DDQN target is Y = R)."""
    done: np.ndarray
    """(K,) bool: the episode ended (goal, no guidance in view, or N_m steps)."""
    state: np.ndarray
    """(K, input_frames, fov, fov, 4) uint8: the state to act on next: the first state of
    the new episode where ``done``, else S'."""
    episodes: list[dict[str, Any]]
    """Stats of the episodes that ended in this step: ``env``, ``episode``, ``return``,
    ``length``, ``success``, ``family``, ``guidance_length``, ``collisions``, ``removed``
    (guidance cells collected), ``max_steps`` (N_m) and ``end`` (``goal``, ``guidance`` or
    ``max_steps``)."""


@dataclass
class _World:
    """One map with its dynamic obstacles, reused by the episodes of one block."""

    block: int
    grid: Grid
    obstacles: DynamicObstacles  # in their start state; every simulator copies them
    starts: np.ndarray  # flat cells a robot may start on: main component, no obstacle start
    goals: np.ndarray  # flat cells of the main component


class TrainingEnv:
    """K independent single-robot training episodes stepped together (section "Training and
    Testing").

    Each episode of environment ``i``: one of ``config.map_families`` drawn at random, with
    its static density on a ``map_size x map_size`` map and ``round(dynamic_density x free
    cells)`` dynamic obstacles; a random free start and goal in the map's main component
    (the start not on an obstacle); the global guidance (a random shortest path); and a
    :class:`mapfbench.sim.Simulator` with the robot as its single agent. The episode ends
    when the robot reaches its goal, when no remaining guidance cell is in its field of
    view, or after N_m = ``episode_base_steps + episode_steps_per_ne x N_e`` steps
    (``config.ne_mode`` says what N_e is). Every ``rerandomize_every`` episodes of an
    environment the obstacles get new starts and goals (and, with ``rerandomize_maps``,
    the maps are regenerated); in between, each episode copies the obstacle set in its
    start state (:meth:`DynamicObstacles.copy`), so nothing is regenerated per episode.

    Parameters
    ----------
    config : G2RLConfig
    seed : int
        Every random choice derives from it: world ``(env, family, block)`` and episode
        ``(env, index)`` have their own named streams, so the run is reproducible and a
        :meth:`state_dict` needs no generator states.
    k : int, optional
        Environments (default ``config.envs``).

    Notes
    -----
    Collisions (for r2) are the simulator's: a move off the map or into a static obstacle,
    or a move rolled back by a conflict with a dynamic obstacle. States are uint8 tensors
    ``(K, input_frames, fov, fov, 4)`` from :class:`g2rl.observation.FrameHistory`.
    """

    def __init__(self, config: G2RLConfig, seed: int, k: int | None = None) -> None:
        if config.ne_mode not in NE_MODES:
            raise ValueError(f"ne_mode must be one of {NE_MODES}, got {config.ne_mode!r}")
        if config.naive_distance not in DISTANCE_METRICS:
            raise ValueError(
                f"naive_distance must be one of {DISTANCE_METRICS}, got {config.naive_distance!r}"
            )
        if config.rerandomize_every < 1:
            raise ValueError(f"rerandomize_every must be positive, got {config.rerandomize_every}")
        if config.map_size < 2:
            raise ValueError(f"map_size must be at least 2, got {config.map_size}")
        if not config.map_families:
            raise ValueError("config.map_families is empty")
        kk = config.envs if k is None else k
        if kk < 1:
            raise ValueError(f"the training environment needs k >= 1, got {kk}")
        self.config = config
        self.seed = int(seed)
        self.k = int(kk)
        n = config.map_size
        self._radius = config.radius
        self._history = FrameHistory(self.k, config)
        self._progress = GuidanceProgress(self.k, (n, n), self._radius)
        self._worlds: dict[tuple[int, int], _World] = {}
        self._sims: list[Simulator | None] = [None] * self.k
        self._blocked: list[np.ndarray] = [np.zeros((n, n), dtype=bool)] * self.k
        self._actions: list[list[int]] = [[] for _ in range(self.k)]
        self._episode = np.zeros(self.k, dtype=np.int64)
        self._family = np.zeros(self.k, dtype=np.int64)
        self._goal = np.zeros(self.k, dtype=np.int64)
        self._steps = np.zeros(self.k, dtype=np.int64)
        self._return = np.zeros(self.k, dtype=np.float64)
        self._collisions = np.zeros(self.k, dtype=np.int64)
        self._removed = np.zeros(self.k, dtype=np.int64)
        self._limit = np.zeros(self.k, dtype=np.int64)
        self.total_steps = 0
        """Transitions made since :meth:`reset`, summed over environments."""
        self._started = False

    # -- shapes -------------------------------------------------------------------------
    @property
    def state_shape(self) -> tuple[int, int, int, int]:
        """Shape of one state: ``(input_frames, fov, fov, 4)``."""
        return self._history.shape

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        """Shape of one frame: ``(fov, fov, 4)``."""
        return (self.config.fov, self.config.fov, FRAME_CHANNELS)

    @property
    def n_actions(self) -> int:
        return 5

    @property
    def episodes_started(self) -> np.ndarray:
        """Index of the current episode of each environment (episodes ended so far)."""
        return self._episode.copy()

    # -- inspection (tests, visualisation) -------------------------------------------------
    def _sim(self, env: int) -> Simulator:
        sim = self._sims[env]
        if sim is None:
            raise RuntimeError("call reset() first")
        return sim

    @property
    def positions(self) -> np.ndarray:
        """Current ``(row, col)`` of each environment's robot, shape (K, 2)."""
        return np.stack([self._sim(i).positions[0] for i in range(self.k)])

    @property
    def goals(self) -> np.ndarray:
        """Goal ``(row, col)`` of each environment's robot, shape (K, 2)."""
        w = self.config.map_size
        return np.stack([self._goal // w, self._goal % w], axis=1)

    def guidance(self, env: int, remaining: bool = True) -> np.ndarray:
        """The guidance of ``env``'s episode: the cells not collected yet, or the whole path."""
        self._sim(env)
        if remaining:
            return self._progress.remaining_cells(env)
        return self._progress.path(env)

    def current_world(self, env: int) -> tuple[str, Grid, DynamicObstacles]:
        """Family, static map and obstacle set (in its start state) of ``env``'s episode."""
        self._sim(env)
        family = int(self._family[env])
        world = self._worlds[(env, family)]
        return self.config.map_families[family], world.grid, world.obstacles

    def current_state(self) -> np.ndarray:
        """The state to act on now, (K, input_frames, fov, fov, 4) uint8 (also after
        :meth:`load_state_dict`)."""
        return self._history.state()

    # -- worlds and episodes -------------------------------------------------------------
    def _world(self, env: int, family: int, block: int) -> _World:
        cfg = self.config
        old = self._worlds.get((env, family))
        if old is not None and old.block == block:
            return old
        name = cfg.map_families[family]
        if cfg.rerandomize_maps or old is None:
            stream = f"g2rl.map/{env}/{name}" + (f"/{block}" if cfg.rerandomize_maps else "")
            grid = generate_map(
                name, cfg.map_size, cfg.map_size, cfg.static_density[family],
                stream_rng(self.seed, stream),
            )  # fmt: skip
        else:
            grid = old.grid
        count = round(cfg.dynamic_density[family] * grid.free_count)
        obstacles = DynamicObstacles.generate(
            grid, count, stream_rng(self.seed, f"g2rl.dynamic/{env}/{name}/{block}")
        )
        goals = np.flatnonzero(grid.components.ravel() == 0)
        if len(goals) < 2:
            raise ValueError(f"a {name} training map has no two connected free cells")
        taken = np.zeros(grid.size, dtype=bool)
        taken[obstacles.cells] = True
        starts = goals[~taken[goals]]
        if len(starts) == 0:
            raise ValueError(f"dynamic obstacles cover every free cell of a {name} map")
        world = _World(block, grid, obstacles, starts, goals)
        self._worlds[(env, family)] = world
        return world

    def _near_goal(self, cells: np.ndarray, s: int, w: int, rng: np.random.Generator) -> int:
        """A cell of ``cells`` (flat ids) other than ``s`` within ``near_goal_radius`` of it."""
        dist = np.abs(cells // w - s // w) + np.abs(cells % w - s % w)
        near = cells[(dist > 0) & (dist <= self.config.near_goal_radius)]
        if len(near) == 0:  # s alone in its part of the component: any other cell
            near = cells[cells != s]
        return int(near[rng.integers(len(near))])

    def _begin(self, env: int) -> None:
        """Start episode ``self._episode[env]`` of ``env`` and push its first frame."""
        cfg = self.config
        j = int(self._episode[env])
        rng = stream_rng(self.seed, f"g2rl.episode/{env}/{j}")
        family = int(rng.integers(len(cfg.map_families)))
        world = self._world(env, family, j // cfg.rerandomize_every)
        grid = world.grid
        s = int(world.starts[rng.integers(len(world.starts))])
        w = grid.width
        g = int(world.goals[rng.integers(len(world.goals) - 1)])
        if g == s:  # uniform over the other cells: s's slot maps to the last one
            g = int(world.goals[-1])
        # drawn only when asked for, so that runs without it keep their episodes
        if cfg.near_goal_share > 0.0 and rng.random() < cfg.near_goal_share:
            g = self._near_goal(world.goals, s, w, rng)
        start, goal = (s // w, s % w), (g // w, g % w)
        path = global_guidance(grid, start, goal, rng)
        length = len(path) - 1
        if cfg.ne_mode == "guidance":
            limit = cfg.episode_base_steps + cfg.episode_steps_per_ne * length
        elif cfg.ne_mode == "episode":
            limit = cfg.episode_base_steps + cfg.episode_steps_per_ne * j
        else:
            limit = cfg.episode_base_steps
        problem = Problem(
            grid,
            np.array([start]),
            np.array([goal]),
            max_steps=max(int(limit), 1),
            at_goal="stay",
            collision="block",
            seed=int(rng.integers(2**31)),
            name=f"g2rl-train/env{env}/episode{j}",
        )
        sim = Simulator(problem, dynamic=world.obstacles)
        self._sims[env] = sim
        self._blocked[env] = grid.blocked
        self._family[env] = family
        self._goal[env] = g
        self._steps[env] = 0
        self._return[env] = 0.0
        self._collisions[env] = 0
        self._removed[env] = 0
        self._limit[env] = limit
        self._actions[env] = []
        self._progress.reset([env], [path])
        self._history.reset([env])
        pos = np.array([start], dtype=np.int64)
        win = local_windows(grid.blocked, sim.entity_map, pos, self._radius)
        guide = self._progress.window(pos, [env])
        self._history.push(encode_frames(win, np.array([_ROBOT]), guide), [env])

    def reset(self) -> np.ndarray:
        """Start the first episode of every environment; their states, (K, T, fov, fov, 4)."""
        self._episode[:] = 0
        self.total_steps = 0
        for i in range(self.k):
            self._begin(i)
        self._started = True
        return self._history.state()

    # -- stepping -----------------------------------------------------------------------
    def _advance(
        self, envs: np.ndarray, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str | None]]:
        """Step ``envs`` with ``actions``; frames, rewards, terminal, done, end reasons."""
        cfg = self.config
        n = len(envs)
        f = cfg.fov
        positions = np.empty((n, 2), dtype=np.int64)
        collided = np.empty(n, dtype=bool)
        windows = np.empty((n, f, f), dtype=np.int64)
        for j, i in enumerate(envs.tolist()):
            sim = self._sims[i]
            assert sim is not None
            sim.step(actions[j : j + 1])
            collided[j] = sim.step_conflicts > 0
            pos = sim.positions
            positions[j] = pos[0]
            windows[j] = local_windows(self._blocked[i], sim.entity_map, pos, self._radius)[0]
            self._actions[i].append(int(actions[j]))
        removed = self._progress.advance(positions, envs)
        reward = step_reward(cfg, self._progress, positions, removed, collided, envs)
        guide = self._progress.window(positions, envs)
        frames = encode_frames(windows, np.zeros(n, dtype=np.int64), guide)
        self._history.push(frames, envs)

        self._steps[envs] += 1
        self._return[envs] += reward
        self._collisions[envs] += collided
        self._removed[envs] += removed
        if cfg.ne_mode == "removed":
            self._limit[envs] = (
                cfg.episode_base_steps + cfg.episode_steps_per_ne * self._removed[envs]
            )
        self.total_steps += n

        w = cfg.map_size
        terminal = positions[:, 0] * w + positions[:, 1] == self._goal[envs]
        lost = ~np.asarray(guide.any(axis=(1, 2)))
        timeout = self._steps[envs] >= self._limit[envs]
        done = terminal | lost | timeout
        ends: list[str | None] = [
            ("goal" if te else "guidance" if lo else "max_steps") if d else None
            for te, lo, d in zip(terminal.tolist(), lost.tolist(), done.tolist(), strict=True)
        ]
        return frames, reward, terminal, done, ends

    def step(self, actions: np.ndarray) -> EnvStep:
        """Apply one action per environment; episodes that end are replaced by new ones.

        Parameters
        ----------
        actions : array of int, shape (K,)
            0 Up, 1 Down, 2 Left, 3 Right, 4 Idle.

        Raises
        ------
        RuntimeError
            Before :meth:`reset`.
        ValueError
            If ``actions`` has the wrong shape or an action is not 0..4.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        act = np.asarray(actions)
        if act.shape != (self.k,):
            raise ValueError(f"expected {self.k} actions, got shape {act.shape}")
        if act.dtype.kind not in "iu":
            as_int = act.astype(np.int64)
            if not np.array_equal(as_int, act):
                raise ValueError(f"actions must be integers, got {act.dtype}")
            act = as_int
        if self.k and (act.min() < 0 or act.max() > 4):
            raise ValueError(f"actions must be in 0..4, got {act.tolist()}")
        act = act.astype(np.int64, copy=False)
        envs = np.arange(self.k)
        frames, reward, terminal, done, ends = self._advance(envs, act)
        next_state = self._history.state()
        episodes: list[dict[str, Any]] = []
        if done.any():
            for i in np.flatnonzero(done).tolist():
                episodes.append(
                    {
                        "env": i,
                        "episode": int(self._episode[i]),
                        "return": float(self._return[i]),
                        "length": int(self._steps[i]),
                        "success": bool(terminal[i]),
                        "family": self.config.map_families[int(self._family[i])],
                        "guidance_length": int(self._progress.length[i]),
                        "collisions": int(self._collisions[i]),
                        "removed": int(self._removed[i]),
                        "max_steps": int(self._limit[i]),
                        "end": ends[i],
                    }
                )
                self._episode[i] += 1
                self._begin(i)
            state = self._history.state()
        else:
            state = next_state.copy()
        return EnvStep(next_state, frames, reward, terminal, done, state, episodes)

    # -- checkpoints --------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly: the seed, episode counters, and the actions
        of each running episode (worlds and episodes are regenerated from the seed and the
        running episodes replayed). Plain Python ints and lists only, so it pickles, JSON
        encodes and passes ``torch.load(weights_only=True)``."""
        return {
            "format": _STATE_FORMAT,
            "seed": self.seed,
            "k": self.k,
            "started": self._started,
            "total_steps": int(self.total_steps),
            "episode": self._episode.tolist(),
            "actions": [list(a) for a in self._actions],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (of an environment with the same config and k).

        Raises
        ------
        ValueError
            If the dict is not a training-environment state or was made with another k.
        """
        if state.get("format") != _STATE_FORMAT:
            raise ValueError(f"not a {_STATE_FORMAT} state (format {state.get('format')!r})")
        if int(state["k"]) != self.k:
            raise ValueError(f"state of {state['k']} environments, this one has {self.k}")
        self.seed = int(state["seed"])
        self._worlds.clear()
        self._started = bool(state["started"])
        if not self._started:
            return
        self._episode[:] = np.asarray(state["episode"], dtype=np.int64)
        acts = [np.asarray(a, dtype=np.int64) for a in state["actions"]]
        if len(acts) != self.k:
            raise ValueError(f"state holds actions of {len(acts)} environments, not {self.k}")
        for i in range(self.k):
            self._begin(i)
        lengths = np.array([len(a) for a in acts])
        for t in range(int(lengths.max(initial=0))):
            envs = np.flatnonzero(lengths > t)
            _, _, _, done, _ = self._advance(envs, np.array([acts[i][t] for i in envs]))
            if done.any():
                raise ValueError("the state's episodes do not replay (another config or seed?)")
        self.total_steps = int(state["total_steps"])
