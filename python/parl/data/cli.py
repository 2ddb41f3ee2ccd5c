"""``parl data``: dataset info and demonstration collection (registered by ``parl.cli``)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from parl.errors import InputError, ParlError

app = typer.Typer(help="Demonstration datasets: collect them, inspect them.", no_args_is_help=True)


def _fail(exc: ParlError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(2)


SplitOption = Annotated[
    str | None, typer.Option(help="paper split as SPLIT/PART, e.g. longer-steps/train")
]


def _split(split: str | None, training_only: bool = False) -> dict:
    """TaskOptions keywords of a ``SPLIT/PART`` option (none when not given)."""
    from parl.envs.babyai import split_options

    if not split:
        return {}
    name, _, part = split.partition("/")
    if training_only and part == "test":
        raise InputError("on-policy data comes from training tasks, not a test split")
    return dict(split_options(name, part))


def _babyai_setting(setting: str) -> None:
    """Refuse a kitchen-only setting name with a pointer to ``collect-kitchen``; say which domain
    a name both domains have means here."""
    from parl.envs import KITCHEN_SETTINGS
    from parl.envs.babyai.options import SETTINGS

    if setting in KITCHEN_SETTINGS and setting not in SETTINGS:
        raise InputError(
            f"{setting!r} is a kitchen setting: parl data collect-kitchen {setting} OUT collects it"
            f" (BabyAI settings: {', '.join(SETTINGS)})"
        )
    if setting in KITCHEN_SETTINGS:
        typer.echo(
            f"collecting the BabyAI {setting} setting (the kitchen's: parl data collect-kitchen"
            f" {setting})",
            err=True,
        )


def _run_collection(out: Path, config: object, workers: int, quiet: bool) -> float:
    """Collect (or resume) ``config`` into ``out``; returns the wall seconds."""
    from parl.data.collect import collect as run

    start = time.perf_counter()
    run(out, config, workers=workers, progress=not quiet)
    return time.perf_counter() - start


@app.command()
def info(
    path: Annotated[Path, typer.Argument(help="dataset directory or shard file")],
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Counts, plan-length histogram and feasible/infeasible ratio of a dataset."""
    from parl.data.dataset import Dataset

    try:
        with Dataset(path, partial=True) as ds:
            data = ds.info()
            expected = ds.meta.get("num_shards")
    except ParlError as exc:
        _fail(exc)
        return
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    shards = f"{data['shards']}" + (f" of {expected}" if expected else "")
    typer.echo(f"{data['path']}: {data['domain']} {data['setting']}, {shards} shards")
    typer.echo(f"  states: {data['states']} x {data['state_shape']} {data['state_dtype']}")
    if "scenes" in data:
        typer.echo(f"  scenes: {data['scenes']}")
        typer.echo(f"  feasible (state, action) labels: {data['label_feasible_ratio']:.4f}")
    for key in (
        "trajectories",
        "successful_trajectories",
        "failure_trajectories",
        "abstract_actions",
        "low_level_steps",
    ):
        typer.echo(f"  {key.replace('_', ' ')}: {data[key]}")
    typer.echo(
        f"  feasible/infeasible actions: {data['feasible']}/{data['infeasible']}"
        f" ({data['feasible_ratio']:.3f} feasible)"
    )
    for key in ("plan_length_histogram", "executed_length_histogram"):
        hist = data[key]
        total = sum(hist.values()) or 1
        typer.echo(f"  {key.replace('_', ' ')}:")
        for length, count in hist.items():
            typer.echo(f"    {length:>2}: {count:>8} ({count / total:6.1%})")


@app.command()
def collect(
    setting: Annotated[str, typer.Argument(help="key-door, all-objects or two-corridors")],
    out: Annotated[Path, typer.Argument(help="dataset directory (resumed if it exists)")],
    num: Annotated[int, typer.Option("--num", "-n", help="number of trajectories")] = 1000,
    workers: Annotated[int, typer.Option("--workers", "-w")] = 2,
    seed: Annotated[int, typer.Option(help="trajectory j uses seed + j")] = 0,
    failure_prob: Annotated[float, typer.Option(help="share of failure trajectories")] = 0.2,
    detour_prob: Annotated[
        float, typer.Option(help="chance of a distractor pick-up before each demonstrated step")
    ] = 0.0,
    explore_prob: Annotated[
        float, typer.Option(help="share of exploration trajectories (plan prefix, random actions)")
    ] = 0.0,
    shard_size: Annotated[int, typer.Option(help="trajectories per shard")] = 1000,
    split: SplitOption = None,
    min_plan_length: Annotated[int | None, typer.Option()] = None,
    max_plan_length: Annotated[int | None, typer.Option()] = None,
    withhold: Annotated[list[str] | None, typer.Option(help="e.g. 'red key' (repeatable)")] = None,
    require: Annotated[list[str] | None, typer.Option(help="goal must name one of these")] = None,
    quiet: Annotated[bool, typer.Option(help="no progress bar")] = False,
) -> None:
    """Collect demonstrations (planner + oracle controller) on N worker processes."""
    from parl.data.collect import CollectConfig

    try:
        _babyai_setting(setting)
        options = _split(split)
        for key, value in (
            ("min_plan_length", min_plan_length),
            ("max_plan_length", max_plan_length),
            ("withhold", withhold),
            ("require", require),
        ):
            if value:
                options[key] = value
        config = CollectConfig(
            setting, num, seed, failure_prob, shard_size, options, detour_prob, explore_prob
        )
        elapsed = _run_collection(out, config, workers, quiet)
    except ParlError as exc:
        _fail(exc)
        return
    typer.echo(f"collected {out} in {elapsed:.1f} s")


@app.command("collect-onpolicy")
def collect_onpolicy(
    bundle: Annotated[Path, typer.Argument(help="bundle whose planner acts")],
    setting: Annotated[str, typer.Argument(help="key-door, all-objects or two-corridors")],
    out: Annotated[Path, typer.Argument(help="dataset directory (resumed if it exists)")],
    num: Annotated[int, typer.Option("--num", "-n", help="number of episodes")] = 1000,
    workers: Annotated[int, typer.Option("--workers", "-w")] = 2,
    seed: Annotated[int, typer.Option(help="episode j uses seed + j")] = 500_000,
    split: SplitOption = None,
    beam: Annotated[int, typer.Option(help="beam width of the acting planner")] = 16,
    horizon: Annotated[int, typer.Option()] = 8,
    threshold: Annotated[float, typer.Option(help="goal acceptance threshold")] = 0.9,
    dedupe: Annotated[bool, typer.Option(help="merge beam nodes (see parl eval)")] = False,
    shard_size: Annotated[int, typer.Option(help="episodes per shard")] = 500,
    quiet: Annotated[bool, typer.Option(help="no progress bar")] = False,
) -> None:
    """Record the closed loop of a bundle's planner on training tasks (on-policy data)."""
    from parl.data.onpolicy import OnPolicyCollectConfig

    try:
        config = OnPolicyCollectConfig(
            setting,
            num,
            str(bundle),
            seed,
            shard_size,
            _split(split, training_only=True),
            beam,
            horizon,
            threshold,
            dedupe,
        )
        elapsed = _run_collection(out, config, workers, quiet)
    except ParlError as exc:
        _fail(exc)
        return
    typer.echo(f"collected {out} in {elapsed:.1f} s")


@app.command("collect-kitchen")
def collect_kitchen(
    setting: Annotated[str, typer.Argument(help="all-objects or sink")],
    out: Annotated[Path, typer.Argument(help="dataset directory (resumed if it exists)")],
    scenes: Annotated[int, typer.Option("--scenes", "-n", help="number of scenes")] = 100,
    workers: Annotated[int, typer.Option("--workers", "-w")] = 2,
    seed: Annotated[int, typer.Option(help="scene i uses seed + i")] = 0,
    shard_size: Annotated[int, typer.Option(help="scenes per shard")] = 40,
    failure_keep: Annotated[float, typer.Option(help="share of failed probes kept")] = 0.5,
    split: Annotated[
        str | None, typer.Option(help="paper split as SPLIT/PART, e.g. new-environment/train")
    ] = None,
    width: Annotated[int, typer.Option(help="camera image width")] = 320,
    height: Annotated[int, typer.Option(help="camera image height")] = 240,
    sampling: Annotated[str, typer.Option(help="random or fps")] = "random",
    quiet: Annotated[bool, typer.Option(help="no progress bar")] = False,
) -> None:
    """Collect kitchen interaction data (3 x 6 actions per scene, plus failures) on N workers."""
    from parl.data.kitchen_demos import KitchenCollectConfig

    try:
        from parl.envs.kitchen.scene import split_options

        options = split_options(*split.partition("/")[::2]) if split else {}
        camera = {"width": width, "height": height, "sampling": sampling}
        config = KitchenCollectConfig(
            setting, scenes, seed, failure_keep=failure_keep, shard_size=shard_size,
            options=options, camera=camera,
        )  # fmt: skip
        elapsed = _run_collection(out, config, workers, quiet)
    except ParlError as exc:
        _fail(exc)
        return
    typer.echo(f"collected {out} in {elapsed:.1f} s")


if __name__ == "__main__":
    app()
