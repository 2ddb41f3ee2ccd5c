"""``parl baselines``: the BabyAI baselines of Table 1 — samples, BC, A2C, evaluation.

Refusals (:class:`parl.errors.ParlError`) are printed as one line by the ``parl`` command.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Annotated

import typer

from parl.eval.tasks import DEFAULT_TASKS, EVAL_SETTINGS, TEST_SEED

baselines_app = typer.Typer(
    help="BabyAI baselines (Table 1): End-to-End and High-Level, BC and A2C.",
    no_args_is_help=True,
)


@baselines_app.command("samples")
def samples_command(
    dataset: Annotated[Path, typer.Argument(help="a BabyAI dataset directory")],
    kind: Annotated[str, typer.Option(help="end-to-end or high-level")] = "high-level",
    limit: Annotated[int, typer.Option(help="read the first N trajectories (0 = all)")] = 0,
) -> None:
    """Build the BC samples of a dataset and print their shapes and label counts."""
    import numpy as np

    from parl.baselines.samples import end_to_end_samples, high_level_samples
    from parl.errors import InputError

    builders = {"end-to-end": end_to_end_samples, "high-level": high_level_samples}
    if kind not in builders:
        raise InputError(f"kind must be one of {', '.join(builders)}, got {kind!r}")
    s = builders[kind](dataset, limit)
    counts = np.bincount(s.targets, minlength=s.num_actions).tolist()
    typer.echo(
        f"{kind}: {len(s)} samples from {s.info['demonstrations']} demonstrations of"
        f" {s.info['trajectories']} trajectories; observations {list(s.observations.shape[1:])},"
        f" tokens {s.tokens.shape[1]}, {s.num_actions} actions, label counts {counts}"
    )


@baselines_app.command("train-bc")
def train_bc_command(
    config: Annotated[Path, typer.Argument(help="a BC config (TOML) under training/")],
    resume: Annotated[bool, typer.Option(help="continue from <run dir>/last.pt")] = False,
) -> None:
    """Behaviour-clone a baseline (``kind = "end-to-end"`` or ``"high-level"``), then export it
    to the policy bundle <run dir>/policy (ONNX, parity-checked)."""
    from parl.errors import InputError
    from parl.policies.bc import BCConfig, train
    from parl.policies.export import export_policy

    cfg = BCConfig.load(config)
    if cfg.kind not in ("end-to-end", "high-level"):
        raise InputError(
            f"{config}: a baseline's kind is end-to-end or high-level, not {cfg.kind!r}"
        )
    last = train(cfg, resume=resume)
    path = export_policy(last, cfg.run_dir / "policy")
    typer.echo(f"trained: {last}; exported {path}")


@baselines_app.command("train-a2c")
def train_a2c_command(
    config: Annotated[Path, typer.Argument(help="an A2C config (TOML) under training/")],
) -> None:
    """Train an A2C baseline for its frame budget; saves <run dir>/model.zip and train.json."""
    from parl.baselines.a2c import A2CConfig, train

    path = train(A2CConfig.load(config))
    typer.echo(f"trained: {path}")


@baselines_app.command("eval")
def eval_command(
    name: Annotated[
        str, typer.Argument(help="end-to-end-bc, end-to-end-a2c, high-level-bc or high-level-a2c")
    ],
    model: Annotated[Path, typer.Argument(help="a BC policy bundle or an A2C model.zip")],
    setting: Annotated[
        list[str] | None,
        typer.Option("--setting", "-s", help=f"one of {', '.join(EVAL_SETTINGS)} (repeatable)"),
    ] = None,
    tasks: Annotated[int, typer.Option(help="test tasks per setting")] = DEFAULT_TASKS,
    seed: Annotated[int, typer.Option(help="task i uses seed + i")] = TEST_SEED,
    envs: Annotated[int, typer.Option(help="episodes run side by side (same episodes)")] = 16,
    out: Annotated[
        Path | None, typer.Option(help="results directory [default: runs/baselines/NAME]")
    ] = None,
) -> None:
    """Success of a baseline on the test tasks, with its 95% Wilson interval; writes
    success-SETTING.json.xz, summary.json and results.md."""
    from parl.baselines.evaluate import baseline, evaluate, write_results, write_table
    from parl.eval.intervals import interval_text, rate_text

    baseline(name)
    out_dir = out or Path("runs/baselines") / name
    for s in setting or ["key-door"]:
        result = evaluate(name, model, s, num_tasks=tasks, seed=seed, envs=envs)
        summary = result.summary()
        trained = (model.parent if model.is_file() else model) / "train.json"
        if trained.is_file():  # an A2C run's frames and wall time, reported beside its results
            out_dir.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(trained, out_dir / f"train-{s}.json")
        write_results(result, out_dir)
        kinds = ", ".join(f"{k}: {v}" for k, v in summary["failure_kinds"].items() if v) or "none"
        typer.echo(
            f"{name} on {s}: success {rate_text(summary['success_rate'])} (95% CI"
            f" {interval_text(summary['success_ci'])}, {summary['successes']}/{summary['tasks']},"
            f" paper {rate_text(summary['paper'])}); failures {kinds}"
        )
    if out_dir.name == name:
        table = write_table(out_dir.parent)
        typer.echo(f"wrote {out_dir} and {table}")
    else:
        typer.echo(f"wrote {out_dir}")


@baselines_app.command("train-gcbc")
def train_gcbc_command(
    config: Annotated[Path, typer.Argument(help="GC-BC recipe (training/kitchen/)")],
    resume: Annotated[bool, typer.Option(help="continue from <run dir>/last.pt")] = False,
) -> None:
    """Train the kitchens' Goal-Conditioned BC baseline (Table 2) on a kitchen dataset."""
    from parl.baselines.gcbc import GCBCConfig, train_gcbc

    last = train_gcbc(GCBCConfig.load(config), resume=resume)
    typer.echo(f"trained {last}")


@baselines_app.command("eval-gcbc")
def eval_gcbc_command(
    checkpoint: Annotated[Path, typer.Argument(help="GC-BC checkpoint (train-gcbc)")],
    column: Annotated[
        list[str],
        typer.Option("--column", "-c", help="Table 2 column(s)"),
    ],
    tasks: Annotated[int, typer.Option(help="tasks per column")] = 200,
    seed: Annotated[int | None, typer.Option(help="first seed [default: the test seeds]")] = None,
    out: Annotated[Path, typer.Option(help="results directory")] = Path("runs/eval/kitchen-gcbc"),
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """GC-BC in the kitchens' closed loop (replanning after every action), on the test seeds."""
    from parl.baselines.gcbc import GCBCPolicy
    from parl.eval.kitchen import TEST_SEED as KITCHEN_TEST
    from parl.eval.kitchen import column as column_by_name
    from parl.eval.kitchen import column_record, run_column, write_record

    policy = GCBCPolicy(checkpoint)
    first = KITCHEN_TEST if seed is None else seed
    out.mkdir(parents=True, exist_ok=True)
    for name in column:
        episodes = run_column(name, lambda env: policy, tasks, first, progress)
        paper = column_by_name(name).paper_gcbc
        record = column_record(name, f"gcbc:{checkpoint}", first, episodes, paper)
        record["supervision"] = {"levels": ["a"], "label": "(a)"}
        record["train_steps"] = policy.steps
        typer.echo(write_record(record, out, "GC-BC "))
