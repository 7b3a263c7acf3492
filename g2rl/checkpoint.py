"""The files of G2RL networks and runs: their names, how they are written and read back safely."""

from __future__ import annotations

import functools
import os
import pickle
import platform
import re
import shutil
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Any

from g2rl.config import G2RLConfig

if TYPE_CHECKING:
    import torch

    from g2rl.network import G2RLNet
    from g2rl.replay import PrioritizedReplay

__all__ = [
    "CHECKPOINT",
    "CHECKPOINT_PACKAGE",
    "POLICY",
    "POLICY_BEST",
    "REPLAY",
    "RESTART_SUFFIX",
    "SHIPPED_PREFIX",
    "CheckpointError",
    "PolicyFile",
    "export_policy",
    "kept_policy_name",
    "load_checkpoint",
    "load_replay",
    "policy_file",
    "read_policy",
    "read_restart",
    "read_resume",
    "restart_config",
    "resume_config",
    "save_export",
    "save_policy",
    "save_restart",
    "save_resume",
    "shipped",
    "versions",
]

CHECKPOINT = "checkpoint.pt"
"""Everything of a run but the replay: networks, optimizer, counters, config, versions, rng
states (tensors and plain data: loads with ``torch.load(weights_only=True)``)."""
REPLAY = "replay.npz"
"""The replay of a run (numpy arrays only, read without pickle)."""
POLICY = "policy.pt"
"""The online network's weights and the config alone (small)."""
POLICY_BEST = "policy_best.pt"
"""The policy of the best greedy evaluation so far (highest success rate, then return)."""
CHECKPOINT_PACKAGE = "g2rl.checkpoints"
"""The package whose directory holds the shipped checkpoints."""
SHIPPED_PREFIX = "shipped:"
"""A policy path that begins so names a file shipped in the package, wherever it is installed:
``shipped:ablation/fov7.pt`` is ``g2rl/checkpoints/ablation/fov7.pt`` (suites use it)."""
RESTART_SUFFIX = "-restart.pt"
"""How the name of a restart file ends (``fov7-restart.pt``): a run's ``checkpoint.pt`` in
half precision, written by :func:`save_restart` (``g2rl export --restart``)."""

_RESTART_FORMAT = 1
_RESTART_WEIGHTS = "float16"
# RMSprop's square_avg are squared gradients, most of them below float16's smallest
# subnormal (6e-8), which would flush them to zero; bfloat16 has float32's range.
_RESTART_MOMENTS = "bfloat16"
_RESTART_NEEDS = frozenset({"restart", "config", "counters", "model", "target", "optimizer"})

# What torch.load raises on a file that is no (complete) torch file: the weights-only
# unpickler fed arbitrary bytes fails in many ways (IndexError, KeyError, struct.error, ...),
# so every Exception of the load counts as "not readable".
_UNREADABLE = (Exception,)


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable or made for another network."""


def shipped(name: str) -> Path:
    """Path of a checkpoint shipped in the package (``g2rl/checkpoints/NAME``)."""
    return Path(str(files(CHECKPOINT_PACKAGE).joinpath(name)))


def kept_policy_name(step: int) -> str:
    """File name of the policy kept at ``step`` when ``keep_policies`` is set."""
    return f"policy-{step}.pt"


def versions() -> dict[str, str]:
    """Versions of the software a run used (stored in checkpoints)."""
    import numpy as np
    import torch

    from mapfbench import __version__

    return {
        "mapfbench": str(__version__),
        "torch": str(torch.__version__),
        "numpy": str(np.__version__),
        "python": platform.python_version(),
    }


def policy_file(path: str | Path) -> Path:
    """The file a policy path names: a shipped file (``shipped:NAME``), a run directory's
    ``policy.pt`` (else its ``checkpoint.pt``), or the path itself.

    Examples
    --------
    >>> policy_file("shipped:g2rl.pt") == shipped("g2rl.pt")
    True
    """
    if isinstance(path, str) and path.startswith(SHIPPED_PREFIX):
        return shipped(path.removeprefix(SHIPPED_PREFIX))
    p = Path(path)
    if p.is_dir():
        return p / POLICY if (p / POLICY).exists() else p / CHECKPOINT
    return p


def _refusal(message: str) -> str | None:
    """What a weights-only load refused, from torch's (long, multi-line) message, or None."""
    if not message.startswith("Weights only load failed"):
        return None
    name = re.search(r"GLOBAL ([\w.]+)", message)
    if name:
        return f"global {name.group(1)}"
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    for i, line in enumerate(lines):
        if "WeightsUnpickler error" in line:
            detail = line.split("WeightsUnpickler error:")[-1].strip()
            return detail or (lines[i + 1] if i + 1 < len(lines) else "")
    return ""


def _load(path: Path) -> Any:
    """``torch.load`` that builds tensors and plain data only, never other pickled objects.

    Raises
    ------
    CheckpointError
        One line naming the file: missing, refused (it holds other Python objects, which a
        pickle could make run code) or unreadable (truncated, not a torch file).
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch: no busy-waiting pools
    import torch

    if not path.is_file():
        raise CheckpointError(f"{path}: G2RL checkpoint not found")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except _UNREADABLE as exc:
        refused = _refusal(str(exc)) if isinstance(exc, pickle.UnpicklingError) else None
        if refused is not None and refused.startswith("global "):
            hint = "; a checkpoint.pt of an older g2rl train?" if "numpy" in refused else ""
            raise CheckpointError(
                f"{path}: refused: holds Python objects beyond tensors and plain data, which only"
                f" an unsafe load would build ({refused}{hint})"
            ) from None
        msg = refused or (str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        raise CheckpointError(
            f"{path}: not a readable G2RL checkpoint (truncated?): {msg}"
        ) from None


def _atomic_save(obj: Any, path: Path) -> None:
    import torch

    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    tmp.replace(path)


# -- policies: policy.pt, policy_best.pt, policy-STEP.pt, exported and shipped files --------
@dataclass(frozen=True)
class PolicyFile:
    """A policy file as read: its weights, its config and the rest of what it records.

    Attributes
    ----------
    path : pathlib.Path
        The file read.
    weights : dict of str to torch.Tensor
        The network's state dict as stored (half precision in shipped files).
    config : G2RLConfig
        The settings the network was trained with.
    meta : dict
        The file's other entries (``versions``, ``step``, ``eval``, ``source``...).
    """

    path: Path
    weights: dict[str, torch.Tensor]
    config: G2RLConfig
    meta: dict[str, Any]

    def network(self) -> G2RLNet:
        """The network of :attr:`config` holding :attr:`weights` (float32, eval mode, cpu).

        Raises
        ------
        CheckpointError
            Weights whose names or shapes do not fit that network.
        """
        from g2rl.network import G2RLNet

        config = self.config
        model = G2RLNet(config)
        expected = model.state_dict()
        state = self.weights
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
                f"{self.path}: weights do not fit the network of its config (fov {config.fov}, "
                f"{config.input_frames} frames, conv {config.conv_channels}, LSTM "
                f"{config.lstm_units}, FC {config.fc_units}): {detail}"
            )
        model.load_state_dict({k: v.float() for k, v in state.items()})
        return model.eval()


def read_policy(path: str | Path) -> PolicyFile:
    """Read a policy file, or the network of a run directory or ``checkpoint.pt``.

    Accepts what ``g2rl train`` writes (``policy.pt``, ``policy_best.pt``, ``policy-STEP.pt``,
    ``checkpoint.pt`` or a run directory) and what ``g2rl export`` writes (the files shipped in
    ``g2rl/checkpoints``). Uncached; see :func:`load_checkpoint` for the cached network.

    Raises
    ------
    CheckpointError
        Naming the file and what was wrong: missing, refused, truncated or not a checkpoint,
        or a bad config.
    """
    p = policy_file(path)
    data = _load(p)
    if not isinstance(data, dict) or "model" not in data or "config" not in data:
        raise CheckpointError(f"{p}: expected a dict with 'model' and 'config' (a g2rl train file)")
    try:
        config = G2RLConfig.from_dict(dict(data["config"]))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{p}: bad config in checkpoint: {exc}") from None
    meta = {k: v for k, v in data.items() if k not in ("model", "config")}
    return PolicyFile(p, data["model"], config, meta)


@functools.lru_cache(maxsize=4)
def load_checkpoint(path: str, device: str = "cpu") -> tuple[G2RLNet, G2RLConfig]:
    """The network (eval mode, on ``device``) and config of a ``policy.pt``-style checkpoint.

    Accepts what ``g2rl train`` writes (``policy.pt``, ``policy_best.pt``, ``checkpoint.pt`` or
    a run directory) and the half-precision files shipped in ``g2rl/checkpoints``.
    Cached per process, so the jobs of one worker share one model. Files are read with
    ``torch.load(weights_only=True)``: one that holds other pickled objects is refused.

    Raises
    ------
    CheckpointError
        Naming the file and what was wrong: missing, refused, truncated or not a checkpoint,
        or weights whose shapes do not fit the network its config describes.

    Examples
    --------
    >>> model, config = load_checkpoint(str(shipped("g2rl.pt")))
    >>> config.fov, model.training
    (15, False)
    """
    policy = read_policy(path)
    return policy.network().to(device), policy.config


def save_policy(
    path: Path,
    weights: dict[str, torch.Tensor],
    config: G2RLConfig,
    step: int,
    *,
    keep: bool = False,
    **extra: Any,
) -> None:
    """Write a policy file (weights, config, versions, step, then ``extra``), atomically.

    With ``keep``, also copy it beside itself as :func:`kept_policy_name` of ``step``.
    """
    _atomic_save(
        {"model": weights, "config": config.to_dict(), "versions": versions(), "step": step}
        | extra,
        path,
    )
    if keep:  # a copy of the file just written, not a second save
        shutil.copyfile(path, path.with_name(kept_policy_name(step)))


def save_export(
    path: Path,
    weights: dict[str, torch.Tensor],
    config: G2RLConfig,
    saved_versions: dict[str, str],
    step: Any,
    source: str | list[str],
) -> None:
    """Write an exported (shippable) policy file: the versions and step(s) of its sources."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_save(
        {
            "model": weights,
            "config": config.to_dict(),
            "versions": saved_versions,
            "step": step,
            "source": source,
        },
        path,
    )


def export_policy(path: Path, sources: Sequence[str | Path], *, half: bool = True) -> Any:
    """Write the network of one policy file, or the mean weights of several, as a shippable
    policy file (:func:`save_export`; what ``g2rl export`` does).

    Parameters
    ----------
    path : pathlib.Path
        The file to write.
    sources : sequence of path
        Files :func:`read_policy` reads, all of one network shape; the first gives the config
        and versions.
    half : bool
        Store the weights in float16 (else float32).

    Returns
    -------
    int or list
        The step of the source, or the steps of the sources.

    Raises
    ------
    CheckpointError
        A source that cannot be read, or a network of another shape than the first's.

    Examples
    --------
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "g2rl.pt"
    >>> export_policy(out, [shipped("g2rl.pt")]) == read_policy(shipped("g2rl.pt")).meta["step"]
    True
    """
    import torch

    if not sources:
        raise ValueError("export_policy needs at least one source")
    mean: dict[str, torch.Tensor] = {}
    steps: list[Any] = []
    first: PolicyFile | None = None
    for source in sources:
        policy = read_policy(source)
        state = policy.network().state_dict()
        if first is None:
            first = policy
            mean = {k: torch.zeros_like(v, dtype=torch.float64) for k, v in state.items()}
        elif state.keys() != mean.keys() or any(v.shape != mean[k].shape for k, v in state.items()):
            raise CheckpointError(f"{policy.path}: another network shape than {sources[0]}")
        for k, v in state.items():
            mean[k] += v.double() / len(sources)
        steps.append(policy.meta.get("step"))
    assert first is not None  # sources is not empty
    step = steps[0] if len(steps) == 1 else steps
    save_export(
        path,
        {k: (v.half() if half else v.float()) for k, v in mean.items()},
        first.config,
        first.meta.get("versions", {}),
        step,
        str(sources[0]) if len(sources) == 1 else [str(s) for s in sources],
    )
    return step


# -- the resume checkpoint: checkpoint.pt and replay.npz -------------------------------------
def save_resume(out_dir: Path, state: dict[str, Any], replay: PrioritizedReplay) -> None:
    """Write a run's resume checkpoint: ``replay.npz`` first, then ``checkpoint.pt``.

    ``state`` must hold tensors and plain data only (``weights_only`` loads nothing else).
    The file records the replay's size and position, which :func:`load_replay` checks, so a
    checkpoint is never paired with another replay.
    """
    replay.save(out_dir / REPLAY)
    _atomic_save(
        state | {"replay": {"count": len(replay), "pos": replay.pos}}, out_dir / CHECKPOINT
    )


def read_resume(out_dir: Path) -> dict[str, Any]:
    """The state dict of the resume checkpoint in ``out_dir`` (see :func:`load_replay`), or of
    the ``checkpoint.pt`` file ``out_dir`` names.

    Raises
    ------
    CheckpointError
        A missing, refused or unreadable file, or one that ``g2rl train`` did not write.
    """
    path = out_dir if out_dir.is_file() else out_dir / CHECKPOINT
    state = _load(path)
    if not isinstance(state, dict) or not {"config", "counters", "replay"} <= set(state):
        raise CheckpointError(f"{path}: not a resume checkpoint of g2rl train")
    return state


def resume_config(out_dir: Path) -> G2RLConfig:
    """The settings of the run whose resume checkpoint is in ``out_dir``.

    Raises
    ------
    CheckpointError
        A missing, refused or unreadable checkpoint, or a bad config.
    """
    state = read_resume(out_dir)
    try:
        return G2RLConfig.from_dict(dict(state["config"]))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{out_dir / CHECKPOINT}: bad config in checkpoint: {exc}") from None


def load_replay(out_dir: Path, replay: PrioritizedReplay, state: dict[str, Any]) -> None:
    """Load the run's ``replay.npz`` into ``replay``, checked against the :func:`read_resume`
    ``state`` it was saved with.

    Raises
    ------
    CheckpointError
        A missing or unreadable replay, or one that is not the checkpoint's.
    """
    path = out_dir / REPLAY
    if not path.is_file():
        raise CheckpointError(f"{path}: the replay of {out_dir / CHECKPOINT} is missing")
    try:
        replay.load(path)
    except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CheckpointError(f"{path}: not a readable replay of this run: {msg}") from None
    saved = state["replay"]
    if (len(replay), replay.pos) != (saved["count"], saved["pos"]):
        raise CheckpointError(f"{path} does not belong to {out_dir / CHECKPOINT}")


# -- the restart file: a checkpoint.pt in half precision, without the replay ---------------
def _cast(tensors: dict[Any, Any], dtype: torch.dtype) -> dict[Any, Any]:
    """``tensors`` with every floating tensor of one dimension or more in ``dtype``; scalars
    (RMSprop's ``step``) keep theirs, so counts stay exact."""
    return {
        k: v.to(dtype) if v.is_floating_point() and v.dim() > 0 else v for k, v in tensors.items()
    }


def _cast_optimizer(state: dict[str, Any], dtype: torch.dtype) -> dict[str, Any]:
    return state | {"state": {i: _cast(s, dtype) for i, s in state["state"].items()}}


def save_restart(path: Path, state: dict[str, Any], *, source: str = "") -> None:
    """Write a restart file: a run's resume state without its replay, in half precision.

    ``state`` is a ``checkpoint.pt``'s (:func:`read_resume`, or ``TrainState.state_dict``).
    The online and target weights go to float16, the optimizer's moments to bfloat16 (they
    are squared gradients, below float16's range); counters, generator states, the
    environments' state, the learning curve and ``best_eval`` are kept as they are; the
    replay is left out. ``TrainState.warm_start`` continues a run from it. About 16 MB for
    the paper's network (2.65 M parameters, three copies of 2 bytes). Loads with
    ``torch.load(weights_only=True)``, and :func:`read_policy` reads its online network.

    Raises
    ------
    ValueError
        ``state`` is not a resume state.

    Examples
    --------
    >>> import tempfile
    >>> from g2rl.train import train
    >>> from g2rl.config import G2RLConfig
    >>> run = Path(tempfile.mkdtemp())
    >>> config = G2RLConfig(map_size=11, map_families=("free",), static_density=(0.0,),
    ...     dynamic_density=(0.0,), fov=5, conv_channels=(4,), lstm_units=8, fc_units=8,
    ...     warmup_steps=32, total_steps=64, envs=2, eval_every=0)
    >>> _ = train(config, run, progress=False)
    >>> save_restart(run / f"tiny{RESTART_SUFFIX}", read_resume(run))
    >>> read_restart(run / f"tiny{RESTART_SUFFIX}")["counters"]["step"]
    64
    """
    import torch

    if not isinstance(state, dict) or not (_RESTART_NEEDS - {"restart"}).issubset(state):
        raise ValueError("save_restart needs the state dict of a checkpoint.pt")
    restart = {
        "format": _RESTART_FORMAT,
        "step": int(state["counters"]["step"]),
        "source": source,
        "weights": _RESTART_WEIGHTS,
        "optimizer": _RESTART_MOMENTS,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_save(
        {k: v for k, v in state.items() if k != "replay"}
        | {
            "model": _cast(state["model"], getattr(torch, _RESTART_WEIGHTS)),
            "target": _cast(state["target"], getattr(torch, _RESTART_WEIGHTS)),
            "optimizer": _cast_optimizer(state["optimizer"], getattr(torch, _RESTART_MOMENTS)),
            "restart": restart,
        },
        path,
    )


def read_restart(path: str | Path) -> dict[str, Any]:
    """The resume state of a restart file (:func:`save_restart`), its tensors in float32.

    The result has the keys of a ``checkpoint.pt`` but ``replay``, and ``restart`` (format,
    step, source file, the precisions it was stored in).

    Raises
    ------
    CheckpointError
        One line naming the file: missing, refused, unreadable, not a restart file, of
        another format, or with a bad config.
    """
    import torch

    p = Path(path)
    data = _load(p)
    if not isinstance(data, dict) or not _RESTART_NEEDS.issubset(data):
        raise CheckpointError(
            f"{p}: not a restart file (g2rl export RUN/checkpoint.pt --restart writes one)"
        )
    fmt = data["restart"].get("format") if isinstance(data["restart"], dict) else None
    if fmt != _RESTART_FORMAT:
        raise CheckpointError(
            f"{p}: restart file format {fmt!r}; this g2rl reads {_RESTART_FORMAT}"
        )
    try:
        G2RLConfig.from_dict(dict(data["config"]))
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{p}: bad config in restart file: {exc}") from None
    try:
        return data | {
            "model": _cast(data["model"], torch.float32),
            "target": _cast(data["target"], torch.float32),
            "optimizer": _cast_optimizer(data["optimizer"], torch.float32),
        }
    except (AttributeError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{p}: malformed restart file: {exc}") from None


def restart_config(path: str | Path) -> G2RLConfig:
    """The settings of the run a restart file continues.

    Raises
    ------
    CheckpointError
        As :func:`read_restart`.
    """
    return G2RLConfig.from_dict(dict(read_restart(path)["config"]))
