"""The ``parl`` command: parse instructions, inspect vocabularies, datasets and bundles, plan."""

from __future__ import annotations

import json
from typing import Annotated

import typer
from typer.core import TyperGroup

from parl.baselines.cli import baselines_app
from parl.data.cli import app as data_app
from parl.demo import demo_command
from parl.errors import InputError, ParlError
from parl.eval.cli import eval_app
from parl.language.cli import parse_command, vocab_command
from parl.policies.cli import policy_app
from parl.training.cli import export_command, train_command


class ParlGroup(TyperGroup):
    """The ``parl`` command group: a :class:`ParlError` from any subcommand is printed as one
    line, ``error: <message>``, and exits with status 2 (no traceback)."""

    def invoke(self, ctx):  # noqa: ANN001, ANN201 - the command group's own signature
        try:
            return super().invoke(ctx)
        except ParlError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None


app = typer.Typer(
    cls=ParlGroup,
    help="parl: learning planning abstractions from language.",
    no_args_is_help=True,
)
app.command("parse", help="Parse an instruction into its formula.")(parse_command)
app.command("vocab", help="Discover the action schema of a dataset or formula file.")(vocab_command)
app.add_typer(data_app, name="data")
app.add_typer(eval_app, name="eval")
app.add_typer(policy_app, name="policy")
app.add_typer(baselines_app, name="baselines")
app.command("demo", help="Plan a BabyAI test scene in closed loop and write a GIF.")(demo_command)
app.command("train", help="Train a model from a config under training/.")(train_command)
app.command("export", help="Export a training checkpoint to a bundle.")(export_command)


@app.command("bundle")
def bundle_command(
    model: Annotated[str, typer.Argument(help="a bundle directory or a shipped model's name")],
    store_search: Annotated[
        list[str] | None,
        typer.Option(
            "--store-search",
            help="store a search setting in the manifest, NAME=VALUE (repeatable), e.g."
            " beam_width=8; the planner then uses it by default",
        ),
    ] = None,
) -> None:
    """Validate a model bundle and print its summary (shapes, search settings, supervision)."""
    from parl.bundle import load_bundle, update_manifest
    from parl.planner import read_search, stored_search
    from parl.planning.onnx_model import OnnxModel

    b = load_bundle(model)
    OnnxModel(b)  # opening the graphs checks their signatures against the manifest
    if store_search:
        search = {**b.manifest.get("search", {}), **_assignments(store_search)}
        read_search(search)  # refused before anything is written
        update_manifest(b.path, search=search)
        b = load_bundle(b.path)
    settings, threads = stored_search(b)
    print(f"{b.path}: {b.domain} bundle, format {b.manifest['format']}")
    print(f"  observation {list(b.observation_shape)}, latent {list(b.latent_shape)}")
    print(f"  {len(b.schema.actions)} actions over {len(b.schema.vocabulary) - 1} words")
    stored = "stored" if "search" in b.manifest else "defaults, none stored"
    print(f"  search ({stored}): {json.dumps({**settings.as_dict(), 'threads': threads})}")
    supervision = b.manifest.get("supervision", {}).get("label", "not declared")
    print(f"  supervision: {supervision}")
    training = b.manifest.get("training", {})
    members = training.get("members")
    if training.get("architecture") == "ensemble" and members:
        print(f"  ensemble of {len(members)}: {', '.join(m.get('bundle', '?') for m in members)}")
        what = "parity against the members (max abs diff)"
    else:
        what = "export parity (max |onnx - torch|)"
    parity = b.manifest.get("parity", {}).get("max_abs_diff")
    if parity:
        print(f"  {what}: {json.dumps(parity)}")
    for low, manifest in (("policy", "policy.json"), ("selector", "selector.json")):
        if (b.path / low / manifest).is_file():
            print(f"  low level: {low}/ ({low} bundle, {manifest})")


@app.command("ensemble")
def ensemble_command(
    members: Annotated[
        list[str], typer.Argument(help="member bundles (directories or shipped names)")
    ],
    out: Annotated[str, typer.Option("--out", "-o", help="the ensemble bundle's directory")],
) -> None:
    """Join bundles of one schema into one bundle whose feasibility is the mean of theirs."""
    from parl.bundle import load_bundle
    from parl.ensemble import build_ensemble

    path = build_ensemble(members, out)
    b = load_bundle(path)
    diffs = b.manifest["parity"]["max_abs_diff"]
    print(f"{path}: ensemble of {len(members)} (mean), latent {list(b.latent_shape)}")
    print(f"  parity against the members (max abs diff): {json.dumps(diffs)}")


def _assignments(items: list[str]) -> dict[str, object]:
    """``["beam_width=8", "dedupe=true"]`` -> ``{"beam_width": 8, "dedupe": True}``."""
    out: dict[str, object] = {}
    for item in items:
        name, eq, value = item.partition("=")
        if not eq or not name:
            raise InputError(f"--store-search takes NAME=VALUE, got {item!r}")
        try:
            out[name] = json.loads(value)
        except json.JSONDecodeError as exc:
            raise InputError(
                f"--store-search {name}: {value!r} is not a number or true/false"
            ) from exc
    return out


if __name__ == "__main__":
    app()
