"""G2RL as a mapfbench policy: global guidance, local frames, one batched greedy forward a step."""

from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from typing import ClassVar

import numpy as np

from g2rl.checkpoint import CheckpointError, load_checkpoint, shipped
from g2rl.execution import ROBUST_STATS, Forward, RobotGuidance, Rule, Step, robust_rules
from g2rl.observation import FrameHistory, frames_from_observation
from mapfbench.actions import IDLE
from mapfbench.observation import Observation
from mapfbench.problem import Problem
from mapfbench.replay import encode_run_guidance
from mapfbench.solvers import Policy

__all__ = [
    "CheckpointError",
    "G2RLNaivePolicy",
    "G2RLNaiveRobustPolicy",
    "G2RLPaperPolicy",
    "G2RLRobustPolicy",
    "load_checkpoint",
    "shipped",
    "solver_stream",
]


class G2RLPaperPolicy(Policy):
    """G2RL (Wang et al.) as the paper executes it, with optional execution rules.

    Registered as ``g2rl`` (and, with the naive-reward checkpoint, ``g2rl-naive``): the
    published method, no rules. ``g2rl-robust`` (:class:`G2RLRobustPolicy`) adds ours.

    Paper, sections "RL-Enhanced Hierarchical Path Planning" and "Application to Reactive
    Multi-Robot Path Planning": every robot computes its global guidance once with A* (ties
    broken at random, seeded), keeps the history of its last N_t observation frames and its
    remaining guidance, and picks the greedy action of the Q-network (a robot standing on
    its goal waits there, which only matters with ``at_goal = "stay"``). All robots share one
    network and one batched forward pass per step; each treats the others as dynamic
    obstacles, with no communication. Observability is local: the checkpoint's field of view.
    Goals are read from each observation: in lifelong runs (``at_goal = "restart"``) a robot
    given a new goal gets new guidance to it, computed as at the start, an empty frame
    history (a new episode for the network, as training starts one after each goal) and
    the rules' :meth:`~g2rl.execution.Rule.new_goals`.

    ``rules`` (none: the paper's policy) run at the points of a step that
    :class:`g2rl.execution.Rule` defines, in their order. ``stat_lost_steps`` counts the
    robot-steps without guidance in view, whatever the rules; each rule adds its counters.

    Parameters
    ----------
    checkpoint : str
        A checkpoint file or ``g2rl train`` run directory, or ``shipped:NAME`` for a file
        shipped with the package (``shipped:ablation/fov7.pt``); empty for the package's
        ``g2rl.pt``.
    threads : int
        Torch intra-op threads. 1 suits ``mapfbench run --jobs 2`` on two cores.
    device : str
        ``cpu``, or ``cuda`` where a GPU is present.
    seed : int
        Mixed into the instance's solver stream for the guidance's tie-breaking.
    rules : sequence of g2rl.execution.Rule
        The execution rules, e.g. :func:`g2rl.execution.robust_rules`.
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
        rules: Sequence[Rule] = (),
    ) -> None:
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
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
        self.radius: int = self.config.radius
        self.rules = list(rules)
        self._torch = torch
        forward: Forward = self._network
        for rule in self.rules:  # the first rule wraps the network, the next wraps it, ...
            forward = functools.partial(rule.forward, inner=forward)
        self._forward = forward

    def reset(self, problem: Problem) -> None:
        stream = [int(self.seed) & 0xFFFFFFFF, *solver_stream(problem)]
        self.guidance = RobotGuidance(problem, self.radius, np.random.default_rng(stream))
        self.history = FrameHistory(problem.num_agents, self.config)
        self.lost_steps = 0
        for rule in self.rules:  # each its own generator: no rule changes another's draws
            rule.reset(problem, self.config, np.random.default_rng([*stream, rule.stream]))

    def act(self, obs: Observation) -> np.ndarray:
        actions = np.full(obs.num_agents, IDLE, dtype=np.int64)
        self._follow_goals(obs)
        # A robot on its goal has collected all its guidance and waits there (at_goal =
        # "stay"; in "disappear" mode it has left the world already).
        at_goal = (obs.positions == obs.goals).all(axis=1)
        idx = np.flatnonzero(obs.active & ~self.guidance.stuck & ~at_goal)
        if len(idx) == 0:
            return actions
        here = obs.positions[idx]
        self.guidance.advance(obs.t, here, idx)
        guide = self.guidance.window(here, idx)
        lost = np.flatnonzero(~guide.any(axis=(1, 2)))  # rows of idx with no guidance in view
        self.lost_steps += len(lost)
        step = Step(obs, idx, here, self.guidance, guide, lost)
        for rule in self.rules:
            rule.before_forward(step)
        self.history.push(
            frames_from_observation(obs, self.guidance.progress, idx, step.guide), idx
        )
        step.values = self.q_values(self.history.state(idx))
        for rule in self.rules:
            rule.on_values(step)
        step.chosen = step.values.argmax(axis=1)
        for rule in self.rules:
            rule.on_actions(step)
        for rule in self.rules:
            rule.after_step(step)
        actions[idx] = step.chosen
        return actions

    def _follow_goals(self, obs: Observation) -> None:
        """New guidance, history and rule state for the robots whose goal changed."""
        changed = np.flatnonzero((obs.goals != self.guidance.goals).any(axis=1) & obs.active)
        if not len(changed):
            return
        here = obs.positions[changed]
        self.guidance.new_goals(changed, obs.goals[changed], here, obs.t)
        self.history.reset(changed)
        for rule in self.rules:
            rule.new_goals(changed, here)

    def q_values(self, state: np.ndarray) -> np.ndarray:
        """Q-values ``(B, actions)`` of states ``(B, T, fov, fov, C)``, through the rules."""
        return self._forward(state)

    _q_values = q_values  # the name benchmarks/g2rl_speed.py times

    def _network(self, state: np.ndarray) -> np.ndarray:
        """The network's Q-values of the states, one batched forward pass."""
        with self._torch.inference_mode():
            return self.model(self._torch.from_numpy(state).to(self.device)).cpu().numpy()

    def stats(self) -> dict[str, float | int | str]:
        """The guidance of every robot, for ``mapfbench render`` (``stat_guidance``),
        ``lost_steps`` (robot-steps with no guidance in view) and the rules' counters."""
        if not hasattr(self, "guidance"):
            return {}
        out: dict[str, float | int | str] = {
            "guidance": encode_run_guidance(self.guidance.events),
            "lost_steps": self.lost_steps,
        }
        for rule in self.rules:
            out.update(rule.stats())
        return out


class G2RLRobustPolicy(G2RLPaperPolicy):
    """G2RL with our execution rules (not the paper's), each a parameter.

    Registered as ``g2rl-robust`` beside ``g2rl`` (:class:`G2RLPaperPolicy`, the published
    method): the rules are ours, added on top of the paper's execution. Each parameter's
    paper value switches its rule off, and with every rule off the actions are ``g2rl``'s.

    The paper's policy (:class:`G2RLPaperPolicy`) with the rules of
    :func:`g2rl.execution.robust_rules`, in this order: ``reguide`` and ``stall_reguide``
    before the forward pass, ``symmetries`` round it, ``exact_goal_value`` on the Q-values,
    then ``epsilon``, ``backoff``, ``loop_escape`` and ``loop_wait`` on the chosen actions
    (docs/g2rl.md, "Executing the policy"). Every counter is reported, 0 for a rule that is off.

    Parameters
    ----------
    checkpoint, threads, device, seed
        As :class:`G2RLPaperPolicy`.
    backoff : float
        Probability that a robot whose last move was rolled back waits one step instead of
        taking its greedy action (default 0.5, as the re-planning and ORCA baselines). A robot
        and a dynamic obstacle entering one free cell together are both rolled back
        (docs/semantics.md), the obstacle mostly retries, and a greedy robot sees the same
        frames and retries too; two G2RL robots do the same to each other. 0 is plain greedy
        execution, the paper's rule (docs/g2rl.md, "Executing the policy").
        ``stat_backoff_waits`` counts the waits.
    epsilon : float
        Probability that a robot takes a uniformly random action instead of its greedy one
        (default 0: greedy, the paper's rule; DQN evaluations often use 0.05, Mnih et al.
        2015). A random step breaks the two-state loops a deterministic greedy policy can
        fall into where its Q-values nearly tie (docs/g2rl.md, "The sixth round").
        ``stat_random_actions`` counts them.
    reguide : bool
        When no remaining guidance cell is in a robot's field of view, compute its guidance
        again with A* from where it stands (default True, a departure: the paper computes
        the guidance once and says nothing of a robot that loses it; its training episodes
        end in that state, so the network has never acted in it; docs/g2rl.md, "The seventh
        round"). False is the paper's rule. ``stat_reguided`` counts the new guidance.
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
        ``g2rl-robust:symmetries=1``.
    """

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
        rules = robust_rules(
            backoff=backoff,
            epsilon=epsilon,
            reguide=bool(reguide),
            loop_escape=loop_escape,
            loop_memory=loop_memory,
            loop_wait=loop_wait,
            stall_reguide=stall_reguide,
            exact_goal_value=bool(exact_goal_value),
            symmetries=symmetries,
        )
        super().__init__(
            checkpoint=checkpoint, threads=threads, device=device, seed=seed, rules=rules
        )

    def stats(self) -> dict[str, float | int | str]:
        """As :meth:`G2RLPaperPolicy.stats`, with every counter of
        :data:`g2rl.execution.ROBUST_STATS` (0 for a rule that is off)."""
        found = super().stats()
        if not found:
            return {}
        return {"guidance": found["guidance"], **{k: found.get(k, 0) for k in ROBUST_STATS}}


class G2RLNaivePolicy(G2RLPaperPolicy):
    """G2RL trained with the paper's naive reward, executed as the paper does.

    Registered as ``g2rl-naive``. Paper, section "Single-Robot Path Planning Results":
    :class:`G2RLPaperPolicy` with a checkpoint that strictly follows the guidance."""

    shipped_name: ClassVar[str] = "g2rl-naive.pt"


class G2RLNaiveRobustPolicy(G2RLRobustPolicy):
    """The naive-reward network with our execution rules (:class:`G2RLRobustPolicy`).

    Registered as ``g2rl-naive-robust``; its parameters are :class:`G2RLRobustPolicy`'s."""

    shipped_name: ClassVar[str] = "g2rl-naive.pt"


def solver_stream(problem: Problem) -> list[int]:
    """Two words of the instance's ``solver`` stream, the seed of G2RL's random draws (every
    mapfbench solver draws from that stream)."""
    return [int(x) for x in problem.rng("solver").integers(0, 2**32, size=2, dtype=np.uint64)]
