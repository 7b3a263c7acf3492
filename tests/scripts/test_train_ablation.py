"""scripts/train_ablation.py: the ablation's models, their settings and where a session starts."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from g2rl.checkpoint import CHECKPOINT, shipped
from g2rl.config import G2RLConfig
from tests.scripts import load_script

ablation = load_script("train_ablation")
MODELS = ablation.read_models(ablation.ABLATION / "models.toml")


def test_the_models_are_the_two_ablations_and_nt4_is_the_fov15_run() -> None:
    assert list(MODELS) == [
        *("fov7", "fov9", "fov11", "fov13", "fov15"),
        *("nt1", "nt2", "nt3", "nt4"),
        *("fov7-b220k", "fov15-b220k", "nt1-b220k"),
    ]
    assert ablation.resolve("nt4", MODELS) == ablation.resolve("fov15", MODELS)
    runs = {ablation.resolve(name, MODELS).run for name in MODELS}
    assert len(runs) == 11  # eight runs for the nine models of B = 100,000, three of 220,000
    budgets = {name: ablation.resolve(name, MODELS).budget for name in MODELS}
    assert {n: b for n, b in budgets.items() if b != 100_000} == {
        "fov7-b220k": 220_000,
        "fov15-b220k": 220_000,
        "nt1-b220k": 220_000,
    }
    configs = {
        name: ablation.model_config(ablation.resolve(name, MODELS).settings, 1000, None)
        for name in MODELS
    }
    assert (configs["fov7-b220k"].fov, configs["nt1-b220k"].n_t) == (7, 1)
    assert [configs[f"fov{f}"].fov for f in (7, 9, 11, 13, 15)] == [7, 9, 11, 13, 15]
    assert {configs[f"fov{f}"].n_t for f in (7, 9, 11, 13, 15)} == {4}
    assert [configs[f"nt{n}"].n_t for n in (1, 2, 3, 4)] == [1, 2, 3, 4]
    assert {configs[f"nt{n}"].fov for n in (1, 2, 3, 4)} == {15}
    assert {c.seed for c in configs.values()} == {0}


def test_every_model_has_the_base_runs_learner_and_the_suites_world() -> None:
    config = ablation.model_config({"fov": 9, "seed": 0}, budget=5000, threads=1)
    with open(shipped("g2rl-train.toml"), "rb") as fh:
        base = tomllib.load(fh)
    assert {k: getattr(config, k) for k in base} == base  # gamma 0.8, learning rate 1e-4 ...
    assert (config.world_vertex, config.world_obstacle_paths) == ("random-winner", "replan")
    assert (config.world_shelf_block, config.world_shelf_aisle) == ((4, 14), (3, 3))
    assert not config.keep_policies
    assert (config.total_steps, config.threads, config.fov) == (5000, 1, 9)
    assert (config.eps_decay_steps, config.per_beta_steps) == (2500, 5000)  # they span B
    untouched = G2RLConfig().to_dict()
    changed = {k for k, v in config.to_dict().items() if v != untouched[k]}
    from_base = {k for k, v in base.items() if v != untouched[k]}  # n_step 1 is the default
    assert changed == {*from_base, "fov", "total_steps", "threads"} | {
        "eps_decay_steps",
        "per_beta_steps",
        "world_vertex",
        "world_obstacle_paths",
        "world_shelf_block",
        "world_shelf_aisle",
    }
    with pytest.raises(ValueError, match="budget"):
        ablation.model_config({"fov": 9, "seed": 0}, budget=0, threads=None)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[a]\nfov = 7\nbudget = 9\n", "needs a seed"),
        ("[a]\nseed = 0\nbudget = 9\n", "needs a seed and fov or n_t"),
        ("[a]\nfov = 7\nseed = 0\n", "needs a budget"),
        ("[a]\nfov = 7\nseed = 0\nbudget = 0\n", "needs a budget"),
        ('[a]\nfov = 7\nseed = 0\nbudget = 9\n[b]\nsame_as = "c"\n', "same_as"),
        ('[a]\nfov = 7\nseed = 0\nbudget = 9\n[b]\nsame_as = "a"\nseed = 1\n', "must be alone"),
        ('[a]\nsame_as = "b"\n[b]\nsame_as = "a"\n', "plain model"),
    ],
)
def test_bad_model_tables_are_refused(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "models.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        ablation.read_models(path)


def test_an_unknown_model_names_the_models(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(ValueError, match="fov7, fov9"):
        ablation.resolve("fov8", MODELS)
    assert ablation.main(["fov8", "--budget", "10", "--runs-dir", str(tmp_path)]) == 2
    assert "no model 'fov8'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_session_resumes_a_local_run_else_warm_restarts_else_starts(tmp_path: Path) -> None:
    out = ablation.outputs("fov7", tmp_path / "ablation")
    assert (out.restart.name, out.curve.name, out.final.name) == (
        "fov7-restart.pt",
        "fov7-learning-curve.csv",
        "fov7.pt",
    )
    run_dir = tmp_path / "runs" / "fov7"
    assert ablation.choose_start(run_dir, out.restart) == "new"
    run_dir.mkdir(parents=True)  # a directory without a checkpoint holds no run
    assert ablation.choose_start(run_dir, out.restart) == "new"
    out.restart.parent.mkdir()
    out.restart.write_bytes(b"")
    assert ablation.choose_start(run_dir, out.restart) == "warm"
    (run_dir / CHECKPOINT).write_bytes(b"")
    assert ablation.choose_start(run_dir, out.restart) == "resume"
