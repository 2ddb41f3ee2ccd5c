"""Typer commands ``parl train CONFIG`` and ``parl export CHECKPOINT DIR`` (registered by
:mod:`parl.cli`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from parl.errors import ParlError


def _fail(exc: ParlError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(2)


def train_command(
    config: Annotated[Path, typer.Argument(help="training config (TOML), e.g. training/tiny.toml")],
    resume: Annotated[
        bool, typer.Option(help="continue from <run dir>/last.pt if present")
    ] = False,
    epochs: Annotated[
        int | None,
        typer.Option(
            help="override the config's epochs (with --resume: train a finished run on,"
            " its schedule stretched)"
        ),
    ] = None,
    out_dir: Annotated[Path | None, typer.Option(help="override the run directory")] = None,
    dataset: Annotated[Path | None, typer.Option(help="override the dataset directory")] = None,
    stop_after: Annotated[
        int | None,
        typer.Option(help="end this run after N epochs; the schedule still spans the config's"),
    ] = None,
    seed: Annotated[
        int | None,
        typer.Option(help="override the config's seed (an ensemble's members: one run per seed)"),
    ] = None,
) -> None:
    """Train the model a recipe names (BabyAI grid model, or with architecture = "objects" the
    kitchen object model); checkpoints every epoch to <run dir>/last.pt (and best.pt).

    For several processes: torchrun --nproc_per_node 2 -m parl.training.train CONFIG (grid) or
    -m parl.training.objects CONFIG (objects).
    """
    from dataclasses import replace

    from parl.training.config import ObjectTrainConfig, load_recipe

    try:
        cfg = load_recipe(config)
        if isinstance(cfg, ObjectTrainConfig):
            from parl.training.objects import train
        else:
            from parl.training.train import train
        if epochs is not None:
            cfg = replace(cfg, epochs=epochs)
        if out_dir is not None:
            cfg = replace(cfg, out_dir=str(out_dir))
        if dataset is not None:
            cfg = replace(cfg, dataset=str(dataset))
        if seed is not None:
            cfg = replace(cfg, seed=seed)
        last = train(cfg, resume=resume, stop_after=stop_after)
    except ParlError as exc:
        _fail(exc)
        return
    typer.echo(f"trained {cfg.name}: {last}")


def export_command(
    checkpoint: Annotated[Path, typer.Argument(help="checkpoint written by parl train")],
    directory: Annotated[Path, typer.Argument(help="bundle directory to write")],
    snap_content: Annotated[
        bool | None,
        typer.Option(
            "--snap-content/--no-snap-content",
            help="snap each rolled cell's content to the nearest real cell's embedding"
            " (content-transition models; needs a margin) or not; default: as the recipe's"
            " [export] table says",
            show_default=False,
        ),
    ] = None,
    snap_margin: Annotated[
        float | None,
        typer.Option(
            help="snap a cell only where its nearest real cell is closer than this (in (0, 1))"
            " times the runner-up; overrides the recipe's [export] snap_margin",
        ),
    ] = None,
) -> None:
    """Export a checkpoint to a bundle (encoder, feasibility, transition ONNX + manifest)."""
    from parl.training.export import export_checkpoint

    try:
        out = export_checkpoint(checkpoint, directory, snap_content, snap_margin)
    except ParlError as exc:
        _fail(exc)
        return
    typer.echo(f"wrote bundle {out}")
