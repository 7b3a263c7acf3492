"""Train one model of the field-of-view and history ablations over several sessions.

Usage::

    python scripts/train_ablation.py fov7 --runs-dir runs/ablation --hours 3
    python scripts/train_ablation.py --quick   # seconds: fov15 on 20x20 maps, a new run of
                                               # 200 steps, then a warm restart to 300

MODEL is a table of ``g2rl/checkpoints/ablation/models.toml`` (``fov7`` ... ``fov15``,
``nt1`` ... ``nt3``; ``nt4`` is the ``fov15`` run); its settings are ``train.toml`` there plus
the table's. The run directory is ``RUNS_DIR/MODEL``. The script

1. resumes that directory exactly if it holds a ``checkpoint.pt``; else warm-restarts it from
   the committed restart file ``g2rl/checkpoints/ablation/MODEL-restart.pt`` if there is one
   (``g2rl train --warm-from``: the replay starts empty and refills); else starts the run;
2. trains to the model's budget (its ``budget`` in models.toml, or ``--budget``), or stops at
   the last checkpoint before ``--hours`` have passed;
3. writes ``MODEL-restart.pt`` (``g2rl export --restart``: about 16 MB) and
   ``MODEL-learning-curve.csv`` into ``g2rl/checkpoints/ablation/``, for git (the restart
   file only while the run is short of its budget: a finished model is its ``MODEL.pt``);
4. once the budget is reached, exports the last policy as ``MODEL.pt`` there (half precision,
   ``g2rl export``), and copies it for each model that names this run (``nt4.pt`` of ``fov15``).

It prints one line per phase. A local run that is behind the committed restart file is
refused (its restart file would overwrite the newer one).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import shutil
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any, Literal, NamedTuple

from _quick import QUICK_TRAINING

from g2rl.checkpoint import (
    CHECKPOINT,
    POLICY,
    RESTART_SUFFIX,
    CheckpointError,
    export_policy,
    read_restart,
    read_resume,
    save_restart,
)
from g2rl.config import G2RLConfig, load_config

__all__ = [
    "ABLATION",
    "ALIAS",
    "Model",
    "Outputs",
    "Start",
    "aliases",
    "choose_start",
    "main",
    "model_config",
    "outputs",
    "read_models",
    "resolve",
]

ABLATION = Path(__file__).resolve().parents[1] / "g2rl" / "checkpoints" / "ablation"
"""The directory of the ablation's settings and of the files for git."""
ALIAS = "same_as"
"""A models.toml key: this model is the run of another (``nt4``: ``same_as = "fov15"``)."""

BUDGET = "budget"
"""A models.toml key: the model's environment steps B (its schedules span them)."""

Start = Literal["new", "warm", "resume"]

QUICK_SETTINGS: dict[str, Any] = {
    **QUICK_TRAINING,
    "envs": 2,
    "warmup_steps": 64,
    "replay_capacity": 1_000,
    "checkpoint_every": 100,
    "log_every": 100,
    "eval_every": 0,
    "eps_decay_steps": 150,
    "per_beta_steps": 300,
}
"""What ``--quick`` sets over every model's settings: tiny maps, few environments, a short
warm-up, so that a new run and a warm restart take seconds; the schedules of the final
budget, 300, from the start, as a run that two sessions share has."""


def read_models(path: Path) -> dict[str, dict[str, Any]]:
    """The tables of a models.toml: model name -> the settings it adds (or ``{ALIAS: name}``).

    Raises
    ------
    ValueError
        A table without a seed or without ``fov`` / ``n_t``, or an alias to no plain model.

    Examples
    --------
    >>> read_models(ABLATION / "models.toml")["fov7"]
    {'fov': 7, 'seed': 0, 'budget': 100000}
    """
    with open(path, "rb") as fh:
        tables = tomllib.load(fh)
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise ValueError(f"{path}: {name} is not a table")
        if ALIAS in table:
            target = tables.get(table[ALIAS])
            if len(table) != 1 or not isinstance(target, dict) or ALIAS in target:
                raise ValueError(f"{path}: [{name}] {ALIAS} must be alone and name a plain model")
        elif "seed" not in table or not {"fov", "n_t"} & set(table):
            raise ValueError(f"{path}: [{name}] needs a seed and fov or n_t")
        elif not isinstance(table.get(BUDGET), int) or table[BUDGET] < 1:
            raise ValueError(f"{path}: [{name}] needs a {BUDGET} of at least 1 step")
    return tables


class Model(NamedTuple):
    """What a model name stands for."""

    run: str
    """The run (another model's for an alias: ``fov15`` for ``nt4``)."""
    settings: dict[str, Any]
    """The settings the run adds to ``train.toml`` (``fov`` or ``n_t``, ``seed``)."""
    budget: int
    """B, the run's environment steps."""


def resolve(name: str, models: dict[str, dict[str, Any]]) -> Model:
    """The run a model name stands for, its settings and budget (an alias gives the other
    model's).

    Raises
    ------
    ValueError
        A name that is no model.

    Examples
    --------
    >>> resolve("nt4", {"fov15": {"fov": 15, "seed": 0, BUDGET: 9}, "nt4": {ALIAS: "fov15"}})
    Model(run='fov15', settings={'fov': 15, 'seed': 0}, budget=9)
    """
    if name not in models:
        raise ValueError(f"no model {name!r}; the models are {', '.join(models)}")
    run = models[name].get(ALIAS, name)
    settings = {k: v for k, v in models[run].items() if k != BUDGET}
    return Model(run, settings, models[run][BUDGET])


def aliases(run: str, models: dict[str, dict[str, Any]]) -> list[str]:
    """The model names that stand for the run ``run`` (``nt4`` for ``fov15``): each gets a copy
    of its ``MODEL.pt``, one blob in git.

    Examples
    --------
    >>> aliases("fov15", {"fov15": {"fov": 15, "seed": 0}, "nt4": {ALIAS: "fov15"}})
    ['nt4']
    """
    return [name for name, table in models.items() if table.get(ALIAS) == run]


def _export_final(
    run: str, models: dict[str, dict[str, Any]], out: Outputs, source: Path, ablation: Path
) -> None:
    export_policy(out.final, [source])
    print(f"{run}: budget reached; exported the last policy as {out.final}")
    for alias in aliases(run, models):
        shutil.copyfile(out.final, outputs(alias, ablation).final)
        print(f"{run}: copied it to {outputs(alias, ablation).final} ({alias} is this run)")


def model_config(
    settings: dict[str, Any], budget: int, threads: int | None, ablation: Path = ABLATION
) -> G2RLConfig:
    """The settings of a model's run: ``train.toml``, the model's, the budget and threads.

    Examples
    --------
    The schedules span the budget unless ``settings`` set them: epsilon falls to its end over
    the first half of it (CleanRL's exploration fraction 0.5), beta rises to 1 over all of it.

    >>> config = model_config({"fov": 7, "seed": 0}, budget=200_000, threads=None)
    >>> config.fov, config.gamma, config.world_vertex, config.total_steps
    (7, 0.8, 'random-winner', 200000)
    >>> config.eps_decay_steps, config.per_beta_steps
    (100000, 200000)
    """
    if budget < 1:
        raise ValueError(f"budget must be at least 1 step, got {budget}")
    schedules = {"eps_decay_steps": max(1, budget // 2), "per_beta_steps": budget}
    extra = {"total_steps": budget} | ({} if threads is None else {"threads": threads})
    return load_config(ablation / "train.toml", **(schedules | settings | extra))


def choose_start(run_dir: Path, restart: Path) -> Start:
    """``resume`` a local run (its ``checkpoint.pt`` exists), else ``warm``-restart from the
    committed restart file if there is one, else start a ``new`` run."""
    if (run_dir / CHECKPOINT).is_file():
        return "resume"
    return "warm" if restart.is_file() else "new"


class Outputs(NamedTuple):
    """The files of one model for git (a named tuple: ``tests/scripts`` imports scripts
    without registering them, which a dataclass needs)."""

    restart: Path
    """``MODEL-restart.pt``: the run but its replay, for ``g2rl train --warm-from``."""
    curve: Path
    """``MODEL-learning-curve.csv``."""
    final: Path
    """``MODEL.pt``: the last policy once the budget is reached (half precision)."""


def outputs(run: str, ablation: Path = ABLATION) -> Outputs:
    """Where the files of the run ``run`` go.

    Examples
    --------
    >>> outputs("fov7", Path("ab")).restart.as_posix()
    'ab/fov7-restart.pt'
    """
    return Outputs(
        ablation / f"{run}{RESTART_SUFFIX}",
        ablation / f"{run}-learning-curve.csv",
        ablation / f"{run}.pt",
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "model", nargs="?", help="a table of models.toml: fov7 ... fov15, nt1 ... nt4"
    )
    parser.add_argument(
        "--budget", type=int, help="environment steps of the run (default: the model's budget)"
    )
    parser.add_argument("--runs-dir", type=Path, help="holds the run dir MODEL (required)")
    parser.add_argument("--hours", type=float, default=None, help="stop before H hours")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default 2)")
    parser.add_argument("--ablation-dir", type=Path, default=ABLATION, help=argparse.SUPPRESS)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--quick", action="store_true", help="seconds: a tiny new run, then a warm restart (CI)"
    )
    return parser


def _step(start: Start, run_dir: Path, restart: Path) -> int:
    if start == "resume":
        return int(read_resume(run_dir)["counters"]["step"])
    return int(read_restart(restart)["counters"]["step"]) if start == "warm" else 0


def _quick() -> int:
    """fov15 with :data:`QUICK_SETTINGS`: a new run to 200 steps, then (its run dir gone, as on
    a fresh machine) a warm restart from the restart file to 300, and the final export (with
    its copy as nt4.pt)."""
    with tempfile.TemporaryDirectory() as tmp:
        ablation, runs = Path(tmp) / "ablation", Path(tmp) / "runs"
        ablation.mkdir()
        for name in ("train.toml", "models.toml"):
            shutil.copyfile(ABLATION / name, ablation / name)
        common = ["fov15", "--runs-dir", str(runs), "--ablation-dir", str(ablation), "--quiet"]
        code = main([*common, "--budget", "200", "--threads", "1"], extra=QUICK_SETTINGS)
        shutil.rmtree(runs)
        return code or main([*common, "--budget", "300", "--threads", "1"], extra=QUICK_SETTINGS)


def main(argv: list[str] | None = None, extra: dict[str, Any] | None = None) -> int:
    """Run the phases above; 0 on success, 2 on a refusal (printed). ``extra``: settings over
    the model's (the quick mode's)."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.quick:
        return _quick()
    if args.model is None or args.runs_dir is None:
        parser.error("MODEL and --runs-dir are required (or --quick)")
    from g2rl.train import CURVE_CSV, train

    try:
        models = read_models(args.ablation_dir / "models.toml")
        run, settings, budget = resolve(args.model, models)
        budget = budget if args.budget is None else args.budget
        config = model_config(settings | (extra or {}), budget, args.threads, args.ablation_dir)
        out, run_dir = outputs(run, args.ablation_dir), args.runs_dir / run
        start = choose_start(run_dir, out.restart)
        step = _step(start, run_dir, out.restart)
        if start == "resume" and out.restart.is_file():
            committed = _step("warm", run_dir, out.restart)
            if committed > step:
                raise ValueError(
                    f"{run_dir} is at step {step:,}, behind {out.restart} ({committed:,}):"
                    " remove the run dir to continue from the restart file"
                )
    except (ValueError, CheckpointError) as exc:
        print(f"{args.model}: {exc}", file=sys.stderr)
        return 2
    alias = f" ({args.model} is the {run} run)" if run != args.model else ""
    print(f"{run}: {start} at step {step:,} of {budget:,}{alias}, {run_dir}")
    if step >= budget and start == "warm":  # nothing to train: the file is the run
        _export_final(run, models, out, out.restart, args.ablation_dir)
        return 0
    if step < budget:
        hours = "" if args.hours is None else f", stopping before {args.hours:g} h"
        print(f"{run}: training to step {budget:,}{hours}", flush=True)
        try:
            train(
                config,
                run_dir,
                resume=start == "resume",
                warm_from=out.restart if start == "warm" else None,
                stop_after=None if args.hours is None else args.hours * 3600.0,
                progress=not args.quiet,
            )
        except ValueError as exc:  # settings that differ from the run's, a bad file
            print(f"{run}: {exc}", file=sys.stderr)
            return 2
    state = read_resume(run_dir)
    step = int(state["counters"]["step"])
    print(f"{run}: stopped at step {step:,} of {budget:,}")
    save_restart(out.restart, state, source=str(run_dir / CHECKPOINT))
    print(f"{run}: wrote {out.restart} ({out.restart.stat().st_size / 1e6:.1f} MB)")
    shutil.copyfile(run_dir / CURVE_CSV, out.curve)
    print(f"{run}: wrote {out.curve}")
    if step >= budget:
        _export_final(run, models, out, run_dir / POLICY, args.ablation_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
