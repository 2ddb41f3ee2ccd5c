"""The ``parl`` command: parse instructions, inspect vocabularies, datasets and bundles, plan."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from parl.data.cli import app as data_app
from parl.demo import demo_command
from parl.eval.cli import eval_app
from parl.language.cli import parse_command, vocab_command
from parl.training.cli import export_command, train_command

app = typer.Typer(help="parl: learning planning abstractions from language.", no_args_is_help=True)
app.command("parse", help="Parse an instruction into its formula.")(parse_command)
app.command("vocab", help="Discover the action schema of a dataset or formula file.")(vocab_command)
app.add_typer(data_app, name="data")
app.add_typer(eval_app, name="eval")
app.command("demo", help="Plan a Key-Door test scene in closed loop and write a GIF.")(demo_command)
app.command("train", help="Train a model from a config under training/.")(train_command)
app.command("export", help="Export a training checkpoint to a bundle.")(export_command)


@app.command("bundle")
def bundle_command(path: Path) -> None:
    """Validate a model bundle and print its summary."""
    from parl.bundle import load_bundle

    b = load_bundle(path)
    print(f"{b.path}: {b.domain} bundle, format {b.manifest['format']}")
    print(f"  observation {list(b.observation_shape)}, latent {list(b.latent_shape)}")
    print(f"  {len(b.schema.actions)} actions over {len(b.schema.vocabulary) - 1} words")
    parity = b.manifest.get("parity", {}).get("max_abs_diff")
    if parity:
        print(f"  export parity (max |onnx - torch|): {json.dumps(parity)}")


if __name__ == "__main__":
    app()
