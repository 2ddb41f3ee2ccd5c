"""``parl policy``: train, export and measure learned policies."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

policy_app = typer.Typer(help="Learned policies: train, export, measure.", no_args_is_help=True)


@policy_app.command("train")
def train_command(
    config: Annotated[Path, typer.Argument(help="policy config (TOML) under training/")],
    resume: Annotated[bool, typer.Option(help="continue from <run dir>/last.pt")] = False,
    stop_after: Annotated[
        int | None, typer.Option(help="end this run after N epochs (the schedule still spans all)")
    ] = None,
) -> None:
    """Behaviour-clone a policy from a dataset; checkpoints to runs/<name>/last.pt."""
    from parl.policies.bc import BCConfig, train

    last = train(BCConfig.load(config), resume=resume, stop_after=stop_after)
    typer.echo(f"trained: {last}")


@policy_app.command("export")
def export_command(
    checkpoint: Annotated[Path, typer.Argument(help="a policy checkpoint (last.pt)")],
    out: Annotated[Path, typer.Argument(help="the policy bundle directory to write")],
) -> None:
    """Export a policy checkpoint to ONNX (parity-checked against torch)."""
    from parl.policies.export import export_policy

    path = export_policy(checkpoint, out)
    typer.echo(f"wrote {path}")


@policy_app.command("skills")
def skills_command(
    policy: Annotated[str, typer.Argument(help="a low-level policy bundle or a shipped name")],
    setting: Annotated[str, typer.Option("--setting", "-s", help="the evaluated setting")],
    tasks: Annotated[int, typer.Option(help="validation tasks to draw states from")] = 100,
    out: Annotated[Path | None, typer.Option(help="write the figures to this JSON file")] = None,
) -> None:
    """Per-action success of a low-level policy on held-out states: along the symbolic plan of
    validation tasks, each action is tried with the policy from the state the oracle reached."""
    import json

    from parl.policies.skills import skill_success

    report = skill_success(policy, setting, tasks)
    for kind, row in report["per_kind"].items():
        typer.echo(
            f"{kind}: {row['rate']:.3f} [{row['ci'][0]:.3f}, {row['ci'][1]:.3f}]"
            f" ({row['successes']}/{row['trials']}), median {row['median_steps']} steps"
            f" (oracle {row['oracle_median_steps']})"
        )
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=1) + "\n")
        typer.echo(f"wrote {out}")


@policy_app.command("train-selector")
def train_selector_command(
    config: Annotated[Path, typer.Argument(help="selector config (TOML) under training/kitchen/")],
    resume: Annotated[bool, typer.Option(help="continue from <run dir>/last.pt")] = False,
) -> None:
    """Train the kitchen's learned selector (the 3-D low-level policy) from demonstrations."""
    from parl.policies.selector import SelectorConfig, train_selector

    typer.echo(f"trained: {train_selector(SelectorConfig.load(config), resume=resume)}")


@policy_app.command("export-selector")
def export_selector_command(
    checkpoint: Annotated[Path, typer.Argument(help="a selector checkpoint (last.pt)")],
    out: Annotated[Path, typer.Argument(help="the selector bundle directory to write")],
) -> None:
    """Export a selector checkpoint to ONNX (parity-checked against torch on rendered scenes)."""
    from parl.policies.selector_bundle import export_selector

    typer.echo(f"wrote {export_selector(checkpoint, out)}")
