"""The files of G2RL networks and runs: their names, how they are written and read back safely."""

from __future__ import annotations

import functools
import os
import pickle
import platform
import re
import shutil
import zipfile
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
    "CheckpointError",
    "PolicyFile",
    "kept_policy_name",
    "load_checkpoint",
    "load_replay",
    "policy_file",
    "read_policy",
    "read_resume",
    "resume_config",
    "save_export",
    "save_policy",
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
    """The file a policy path names: a run directory's ``policy.pt`` (else its
    ``checkpoint.pt``), or the path itself."""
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
    """The state dict of the resume checkpoint in ``out_dir`` (see :func:`load_replay`).

    Raises
    ------
    CheckpointError
        A missing, refused or unreadable file, or one that ``g2rl train`` did not write.
    """
    path = out_dir / CHECKPOINT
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
