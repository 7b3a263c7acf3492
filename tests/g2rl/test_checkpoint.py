"""The checkpoint files: safe loading, one-line errors, shipped files, an exact train state."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from g2rl.checkpoint import (
    CHECKPOINT,
    POLICY,
    REPLAY,
    SHIPPED_PREFIX,
    CheckpointError,
    load_checkpoint,
    load_replay,
    read_policy,
    read_resume,
    resume_config,
    save_policy,
    shipped,
)
from g2rl.cli import main
from g2rl.config import G2RLConfig
from g2rl.network import G2RLNet
from g2rl.train import _act_and_store, _training_env, load_policy, train
from g2rl.train_state import TrainState
from tests.g2rl.test_train import QUICK

TINY = G2RLConfig(fov=5, conv_channels=(4,), lstm_units=8, fc_units=8, warmup_steps=32)

# QUICK with n-step returns, so that the n-step buffer holds states between steps.
RUN = QUICK.replace(n_step=3, total_steps=160)


def _policy(path: Path, config: G2RLConfig = TINY) -> Path:
    torch.manual_seed(0)
    save_policy(path, G2RLNet(config).state_dict(), config, 7)
    return path


# -- files that hold more than tensors are refused ----------------------------------------
def _touch(path: str) -> None:
    Path(path).write_text("the checkpoint ran code")


class _Payload:
    """Unpickling it calls ``_touch``: what a malicious checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Callable[[str], None], tuple[str]]:
        return _touch, (str(self.marker),)


def _malicious(path: Path, marker: Path) -> Path:
    weights = G2RLNet(TINY).state_dict()
    torch.save({"model": weights, "config": TINY.to_dict(), "step": _Payload(marker)}, path)
    return path


def test_the_malicious_file_does_run_code_under_an_unsafe_load(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    torch.load(_malicious(tmp_path / "evil.pt", marker), weights_only=False)
    assert marker.exists()  # so the refusals below are refusals of a live payload


def _solver_load(path: Path) -> None:
    load_checkpoint.cache_clear()
    load_checkpoint(str(path))


def _resume(path: Path) -> None:
    run = path.parent / "run"
    run.mkdir()
    path.replace(run / CHECKPOINT)
    train(TINY.replace(threads=1), run, resume=True, progress=False)


def _init_from(path: Path) -> None:
    train(TINY.replace(init_from=str(path), threads=1), path.parent / "run", progress=False)


@pytest.mark.parametrize(
    "reader",
    [_solver_load, _resume, _init_from, load_policy, read_policy],
    ids=["solver", "resume", "init_from", "load_policy", "read_policy"],
)
def test_a_malicious_pickle_is_refused_with_one_line_naming_the_file(
    tmp_path: Path, reader: Callable[[Path], Any]
) -> None:
    marker = tmp_path / "ran"
    path = _malicious(tmp_path / "evil.pt", marker)
    with pytest.raises(CheckpointError) as caught:
        reader(path)
    message = str(caught.value)
    assert "\n" not in message
    assert "refused" in message and "_touch" in message
    assert "evil.pt" in message or CHECKPOINT in message
    assert not marker.exists()


def test_export_and_resume_on_the_command_line_refuse_a_malicious_pickle(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    evil = _malicious(tmp_path / "evil.pt", marker)
    export = CliRunner().invoke(main, ["export", str(evil), "--out", str(tmp_path / "out.pt")])
    assert export.exit_code == 1, export.output
    assert export.output.count("\n") == 1 and "evil.pt: refused" in export.output
    assert not (tmp_path / "out.pt").exists()

    run = tmp_path / "run"
    run.mkdir()
    _malicious(run / CHECKPOINT, marker)
    resumed = CliRunner().invoke(main, ["train", "--out", str(run), "--resume", "--quiet"])
    assert resumed.exit_code == 2, resumed.output
    assert f"{CHECKPOINT}: refused" in resumed.output.replace("\n", " ")
    assert not marker.exists()


def test_numpy_arrays_pickled_in_a_checkpoint_are_refused(tmp_path: Path) -> None:
    # what checkpoint.pt held before: its environments' states as a numpy array
    path = tmp_path / CHECKPOINT
    torch.save({"config": TINY.to_dict(), "counters": {}, "replay": {}, "x": np.zeros(3)}, path)
    with pytest.raises(CheckpointError, match=r"checkpoint\.pt: refused.*numpy"):
        read_resume(tmp_path)


# -- truncated and wrong files -------------------------------------------------------------
def _cut(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_a_truncated_policy_gives_one_line_naming_the_file(tmp_path: Path) -> None:
    path = _policy(tmp_path / "cut.pt")
    _cut(path)
    with pytest.raises(CheckpointError, match=r"cut\.pt: not a readable G2RL checkpoint") as e:
        read_policy(path)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "content",
    [b"root:x:0:0:root:/root:/bin/bash\n", b"", bytes(range(256)) * 4, b"PK\x03\x04broken"],
    ids=["text", "empty", "bytes", "zip-header"],
)
def test_a_file_that_is_no_torch_file_gives_one_line(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "other.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=r"other\.pt: not a readable G2RL checkpoint") as e:
        load_checkpoint(str(path))
    assert "\n" not in str(e.value) and "root:x" not in str(e.value)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run")
    train(RUN, out, progress=False)
    return out


def test_truncated_resume_checkpoint_and_replay_give_one_line(
    run_dir: Path, tmp_path: Path
) -> None:
    for name in (CHECKPOINT, REPLAY):
        run = tmp_path / name
        run.mkdir()
        for f in (CHECKPOINT, REPLAY):
            (run / f).write_bytes((run_dir / f).read_bytes())
        _cut(run / name)
        with pytest.raises(CheckpointError, match=f"{name}: not a readable") as caught:
            train(RUN.replace(total_steps=240), run, resume=True, progress=False)
        assert "\n" not in str(caught.value)


def test_a_replay_of_another_checkpoint_is_refused(run_dir: Path) -> None:
    state = read_resume(run_dir)
    replay = TrainState.start(RUN, _training_env).replay
    load_replay(run_dir, replay, state)  # its own replay loads
    other = state | {"replay": {"count": state["replay"]["count"] - 1, "pos": 0}}
    with pytest.raises(CheckpointError, match=r"replay\.npz does not belong to .*checkpoint\.pt"):
        load_replay(run_dir, replay, other)


def test_a_file_without_weights_or_config_is_not_a_checkpoint(tmp_path: Path) -> None:
    torch.save({"model": {}}, tmp_path / "a.pt")
    with pytest.raises(CheckpointError, match=r"a\.pt: expected a dict with 'model' and"):
        read_policy(tmp_path / "a.pt")
    torch.save({"model": {}, "config": {"fov": 4}}, tmp_path / "b.pt")
    with pytest.raises(CheckpointError, match=r"b\.pt: bad config in checkpoint: fov"):
        read_policy(tmp_path / "b.pt")
    torch.save({"model": {}, "config": TINY.to_dict()}, tmp_path / CHECKPOINT)
    with pytest.raises(CheckpointError, match="not a resume checkpoint"):
        resume_config(tmp_path)


# -- what reads what -------------------------------------------------------------------------
def test_a_run_directory_reads_its_policy_else_its_checkpoint(
    run_dir: Path, tmp_path: Path
) -> None:
    policy = read_policy(run_dir)
    assert policy.path == run_dir / POLICY and policy.meta["step"] == RUN.total_steps
    (tmp_path / CHECKPOINT).write_bytes((run_dir / CHECKPOINT).read_bytes())
    resumed = read_policy(tmp_path)
    assert resumed.path == tmp_path / CHECKPOINT and resumed.config == RUN
    for k, v in policy.weights.items():
        assert torch.equal(v, resumed.weights[k]), k
    assert resume_config(run_dir) == RUN
    with pytest.raises(CheckpointError, match="G2RL checkpoint not found"):
        read_policy(tmp_path / "empty")


def test_a_shipped_name_reads_the_packages_file_wherever_the_work_directory_is(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    policy = read_policy(SHIPPED_PREFIX + "g2rl-naive.pt")
    assert policy.path == shipped("g2rl-naive.pt") and policy.path.is_absolute()
    with pytest.raises(CheckpointError, match=r"ablation/none\.pt: G2RL checkpoint not found"):
        read_policy(SHIPPED_PREFIX + "ablation/none.pt")
    (tmp_path / "shipped:g2rl.pt").mkdir()  # the prefix wins over a local directory so named
    assert read_policy("shipped:g2rl.pt").path == shipped("g2rl.pt")


@pytest.mark.parametrize("name", ["g2rl.pt", "g2rl-naive.pt"])
def test_the_shipped_checkpoints_load_weights_only(name: str) -> None:
    data = torch.load(shipped(name), weights_only=True)
    assert all(v.dtype == torch.float16 for v in data["model"].values())
    load_checkpoint.cache_clear()
    model, config = load_checkpoint(str(shipped(name)))
    x = torch.randint(
        0, 255, (2, config.input_frames, config.fov, config.fov, 4), dtype=torch.uint8
    )
    q = model(x)
    assert q.shape == (2, config.n_actions) and torch.isfinite(q).all()
    for k, v in model.state_dict().items():
        assert torch.equal(v, data["model"][k].float()), k


# -- the train state -------------------------------------------------------------------------
def test_train_state_round_trips_through_a_weights_only_file(tmp_path: Path) -> None:
    ts = TrainState.start(RUN, _training_env)
    for _ in range(5):
        _act_and_store(ts, 0.5)
    assert any(ts.nstep.state_dict()["pending"])  # states wait in the n-step buffer
    torch.save(ts.state_dict(), tmp_path / "state.pt")
    back = TrainState.start(RUN.replace(seed=RUN.seed + 1), _training_env)  # another run's state
    back.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=True))
    assert back.counters == ts.counters and back.state.dtype == ts.state.dtype
    for _ in range(5):  # both continue alike: same actions, states and pending transitions
        _act_and_store(ts, 0.5)
        _act_and_store(back, 0.5)
        np.testing.assert_array_equal(back.state, ts.state)
    pend_a, pend_b = ts.nstep.state_dict()["pending"], back.nstep.state_dict()["pending"]
    assert [[(a, r) for _, a, r in p] for p in pend_a] == [
        [(a, r) for _, a, r in p] for p in pend_b
    ]
    for pa, pb in zip(pend_a, pend_b, strict=True):
        for (sa, _, _), (sb, _, _) in zip(pa, pb, strict=True):
            np.testing.assert_array_equal(sa, sb)
    assert back.rng.bit_generator.state == ts.rng.bit_generator.state


def test_resume_with_n_step_returns_continues_exactly(run_dir: Path, tmp_path: Path) -> None:
    train(RUN.replace(total_steps=RUN.checkpoint_every), tmp_path, progress=False)
    train(RUN, tmp_path, resume=True, progress=False)
    a, b = read_resume(run_dir), read_resume(tmp_path)
    for key in ("model", "target"):
        for k, v in a[key].items():
            assert torch.equal(v, b[key][k]), (key, k)
    assert a["counters"] | {"wall": 0} == b["counters"] | {"wall": 0}
    assert a["counters"]["updates"] > 0
    assert torch.equal(a["env_state"], b["env_state"])
