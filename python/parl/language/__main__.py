"""``python -m parl.language parse|vocab ...``: the language commands on their own."""

from __future__ import annotations

import typer

from parl.language.cli import parse_command, vocab_command

app = typer.Typer(add_completion=False, help=__doc__)
app.command("parse")(parse_command)
app.command("vocab")(vocab_command)

if __name__ == "__main__":
    app()
