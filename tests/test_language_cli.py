"""``parl parse`` and ``parl vocab`` (the command functions, on a Typer app of their own)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from parl.actions import AbstractAction, ActionSchema
from parl.errors import DatasetError, SchemaError
from parl.language import Formula, render
from parl.language.cli import parse_command, vocab_command
from parl.language.corpus import generate, read_formulas
from parl.language.domains import babyai_schema, kitchen_schema

app = typer.Typer()
app.command("parse")(parse_command)
app.command("vocab")(vocab_command)
runner = CliRunner()


def test_parse_prints_the_formula() -> None:
    result = runner.invoke(app, ["parse", "First pick up the red key, then open the red door"])
    assert result.exit_code == 0, result.output
    first, second = result.output.splitlines()
    assert json.loads(first) == [
        {"name": "pick_up", "args": [["red", "key"]]},
        {"name": "open", "args": [["red", "door"]]},
    ]
    assert second == "(pick-up red key) (open red door)"


def test_parse_with_the_papers_naming() -> None:
    sentence = "Pick up the blue mug from the sink, place it in the cabinet."
    result = runner.invoke(app, ["parse", "--paper", sentence])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output.splitlines()[0])[0]["name"] == "pick_up"
    result = runner.invoke(app, ["parse", sentence])
    assert json.loads(result.output.splitlines()[0])[0]["name"] == "pick"


def test_parse_reports_errors_without_a_traceback() -> None:
    result = runner.invoke(app, ["parse", "pick up the rde key"])
    assert result.exit_code == 2
    assert "error: unknown word: 'rde' (did you mean 'red'" in result.output
    assert "Traceback" not in result.output


def test_vocab_prints_the_discovered_table(tmp_path: Path) -> None:
    withheld = AbstractAction.of("pick", "red bowl", [])
    path = tmp_path / "kitchen.jsonl"
    sentences = generate(kitchen_schema(), 500, seed=1, withhold=[withheld])
    path.write_text("\n".join(json.dumps({"instruction": s}) for s in sentences))
    result = runner.invoke(app, ["vocab", str(path)])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].split(None, 1) == ["verb", "pick, place"]
    assert lines[1].split(None, 1) == ["color", "blue, brown, green, grey, red, yellow"]
    assert lines[2].split(None, 1) == [
        "type",
        "bowl, food, medicine-bottle, mug, pan, water-bottle",
    ]
    assert lines[3].split(None, 1) == [
        "location",
        "cabinet, left-counter, right-counter, sink, top-shelf",
    ]
    assert lines[-1] == "360 actions"
    result = runner.invoke(app, ["vocab", str(path), "--json"])
    schema = ActionSchema.from_json(result.output)
    assert set(schema.actions) == set(kitchen_schema().actions)


def test_vocab_of_a_missing_or_bad_file_is_an_error(tmp_path: Path) -> None:
    result = runner.invoke(app, ["vocab", str(tmp_path / "nope.json")])
    assert result.exit_code == 2 and "no such file" in result.output
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(["pick up the red key", "pick up the red spoon"]))
    result = runner.invoke(app, ["vocab", str(bad)])
    assert result.exit_code == 2 and f"{bad}[1]" in result.output and "'spoon'" in result.output


def test_read_formulas_accepts_instructions_and_formulas(tmp_path: Path) -> None:
    path = tmp_path / "mixed.json"
    items = [
        "pick up the red key",
        [{"name": "open", "args": [["red", "door"]]}],
        {"formula": [{"name": "pick_up", "args": [["blue", "ball"]]}]},
        {"sentence": "open the blue door"},
    ]
    path.write_text(json.dumps({"instructions": items}))
    got = [str(f) for f in read_formulas(path)]
    assert got == [
        "(pick-up red key)",
        "(open red door)",
        "(pick-up blue ball)",
        "(open blue door)",
    ]
    (tmp_path / "x.jsonl").write_text('"open the red door"\n{oops\n')
    with pytest.raises(DatasetError, match="x.jsonl:2: not valid JSON"):
        read_formulas(tmp_path / "x.jsonl")


def test_vocab_reads_a_parl_data_shard(tmp_path: Path) -> None:
    pytest.importorskip("h5py")
    pytest.importorskip("minigrid")
    import numpy as np

    from parl.data.dataset import write_shard
    from parl.data.records import Trajectory

    def traj(i: int, instruction: str, actions: list[AbstractAction]) -> Trajectory:
        n = len(actions)
        return Trajectory(
            index=i,
            seed=i,
            instruction=instruction,
            goal=actions[-1],
            plan_length=n,
            actions=actions,
            feasible=[True] * n,
            states=np.zeros((n + 1, 13, 13, 5), np.uint8),  # a BabyAI state
            low_observations=np.zeros((0, 1, 1, 3), np.uint8),
            low_actions=np.zeros(0, np.int8),
            segments=np.zeros(n + 1, np.int64),
            success=True,
            failure=False,
        )

    actions = [a for a in babyai_schema().actions if a != AbstractAction.of("pick-up", "red key")]
    shard = write_shard(
        tmp_path / "shard-00000.h5",
        [traj(i, render([a]), [a]) for i, a in enumerate(actions)],
    )
    result = runner.invoke(app, ["vocab", str(shard)])
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[-1] == "24 actions"


def test_formula_json_is_validated() -> None:
    ok = Formula.from_json('[{"name": "place", "args": [["red", "mug"], ["sink"]]}]')
    assert str(ok) == "(place red mug sink)"
    for bad, message in [
        ("[]", "non-empty list"),
        ('{"name": "open"}', "non-empty list"),
        ('[{"name": "open"}]', "needs a list 'args'"),
        ('[{"args": [["red"]]}]', "non-empty string 'name'"),
        ('[{"name": "open", "args": ["red door"]}]', "must be a list of concept strings"),
        ('[{"name": "open", "args": [["red", "red"]]}]', "repeats a concept"),
        ('[{"name": "open", "args": [], "why": 1}]', "unexpected field"),
        ("[{'name': 'open'}]", "not valid JSON"),
    ]:
        with pytest.raises(SchemaError, match=message):
            Formula.from_json(bad)
