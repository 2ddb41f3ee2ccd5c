"""Results files and the ``parl eval`` commands."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from parl.cli import app
from parl.eval.harness import evaluate_setting
from parl.eval.report import load_results, read_setting, write_setting, write_summary
from parl.planning.sources import OracleSource

runner = CliRunner()


@pytest.fixture(scope="module")
def babyai_bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from parl.eval.random_bundle import make_random_bundle

    return make_random_bundle(tmp_path_factory.mktemp("babyai") / "bundle")


@pytest.fixture(scope="module")
def held_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from parl.data.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("data") / "held-out"
    config = CollectConfig("key-door", 24, seed=2_000_000, failure_prob=0.5, shard_size=12)
    return collect(out, config, workers=1, progress=False)


def test_results_files(tmp_path: Path) -> None:
    for name, revisit in (("two-corridors", False), ("key-door", True)):
        result = evaluate_setting(
            name, OracleSource(), num_tasks=3, progress=False, revisit_mask=revisit
        )
        write_setting(result, tmp_path)
    paths = write_summary(tmp_path)
    assert "revisit masks in some settings only" in paths["markdown"].read_text()
    write_setting(
        evaluate_setting("two-corridors", OracleSource(), num_tasks=3, progress=False), tmp_path
    )
    paths = write_summary(tmp_path)
    assert (
        "and at a revisited state the actions executed from it before"
        in paths["markdown"].read_text()
    )
    assert {p.name for p in paths.values()} == {"summary.json", "results.md", "success.png"}
    assert paths["chart"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = paths["markdown"].read_text()
    assert md.index("Key-Door (longer steps)") < md.index("Two-Corridors (longer steps)")
    assert "| **1.000** | 0.438–1.000 | 0.870 |" in md and "| 0.438–1.000 | 0.940 |" in md
    summary = json.loads(paths["summary"].read_text())
    assert summary["settings"]["key-door"]["success_rate"] == 1.0
    loaded = load_results(tmp_path)
    assert [r["setting"] for r in loaded] == ["key-door", "two-corridors"]
    assert len(loaded[0]["episodes"]) == 3 and loaded[0]["seed"] == 1_000_000


def test_eval_run_cli_oracle_and_bundle(tmp_path: Path, babyai_bundle: Path) -> None:
    res = runner.invoke(
        app,
        [
            "eval",
            "run",
            "--oracle",
            "-s",
            "key-door",
            "--tasks",
            "2",
            "--out",
            str(tmp_path),
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    assert (
        "key-door (closed loop): success 1.000 (95% CI 0.342–1.000, 2/2, paper 0.870)" in res.output
    )
    res = runner.invoke(
        app,
        [
            "eval",
            "run",
            str(babyai_bundle),
            "-s",
            "all-objects-red-key",
            "--tasks",
            "2",
            "--beam",
            "4",
            "--horizon",
            "3",
            "--transition-batch",
            "3",
            "--reference",
            "--out",
            str(tmp_path),
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    data = read_setting(tmp_path / "success-all-objects-red-key.json.xz")
    assert data["search"]["beam_width"] == 4 and data["search"]["horizon"] == 3
    assert data["search"]["transition_batch"] == 3
    assert data["summary"]["reference_compared"] == data["summary"]["reference_identical"]
    table = (tmp_path / "results.md").read_text()
    assert "All-Objects (novel combination: red key)" in table
    assert "beam 4, horizon 3, threshold 0.5, transition batch 3" in table


def refusal(args: list[str]) -> str:
    """The one line a refused ``parl`` command prints, after checking its exit status."""
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    return lines[0]


def test_eval_refusals_are_one_line(
    tmp_path: Path, object_bundle: Path, babyai_bundle: Path
) -> None:
    assert "domain 'babyai'" in refusal(["eval", "run", str(object_bundle), "--tasks", "1"])
    overlapping = tmp_path / "overlap"
    shutil.copytree(babyai_bundle, overlapping)
    manifest = json.loads((overlapping / "manifest.json").read_text())
    manifest["data"] = {"train": {"seed": 1_000_002, "num_trajectories": 10}}
    (overlapping / "manifest.json").write_text(json.dumps(manifest))
    out = tmp_path / "out"
    line = refusal(
        ["eval", "run", str(overlapping), "-s", "key-door", "--tasks", "3", "--out", str(out)]
    )
    assert "test seeds [1000000, 1000003) overlap the training seeds [1000002, 1000012)" in line
    assert not out.exists()
    for command in ("sweep", "diagnose"):
        line = refusal(["eval", command, str(overlapping), "-s", "key-door", "--seed", "1000000"])
        assert "overlap" in line
    assert "unknown evaluation setting 'key-dor'" in refusal(
        ["eval", "run", str(babyai_bundle), "-s", "key-dor", "--tasks", "1"]
    )
    assert "no bundle directory" in refusal(["eval", "run", str(tmp_path / "none"), "--tasks", "1"])
    assert "unknown evaluation setting" in refusal(
        ["eval", "sweep", str(babyai_bundle), "-s", "nowhere", "--tasks", "1"]
    )


def test_results_go_under_runs_unless_out_says(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(
        app, ["eval", "run", "--oracle", "-s", "key-door", "--tasks", "1", "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "runs" / "eval" / "success-key-door.json.xz").is_file()
    assert not (tmp_path / "results").exists()
    res = runner.invoke(app, ["eval", "report"])
    assert res.exit_code == 0 and "runs/eval/results.md" in res.output
    assert not (tmp_path / "results").exists()


def test_open_loop_has_its_own_file_and_table(tmp_path: Path) -> None:
    base = ["eval", "run", "--oracle", "-s", "all-objects", "--tasks", "2", "--out", str(tmp_path)]
    for extra in ([], ["--open-loop"]):
        res = runner.invoke(app, [*base, *extra, "--no-progress"])
        assert res.exit_code == 0, res.output
    assert "all-objects (open loop): success 1.000" in res.output
    closed = read_setting(tmp_path / "success-all-objects.json.xz")
    opened = read_setting(tmp_path / "open-loop-all-objects.json.xz")
    assert (closed["mode"], opened["mode"]) == ("closed loop", "open loop")
    assert opened["summary"]["planning_steps"] == 2 < closed["summary"]["planning_steps"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["open_loop"]["all-objects"]["paper"] == 0.65
    md = (tmp_path / "results.md").read_text()
    head, tail = md.split("## Without replanning")
    assert "| All-Objects (longer steps) | 2 | **1.000** | 0.342–1.000 | 0.890 |" in head
    assert "| All-Objects (longer steps) | 2 | **1.000** | 0.342–1.000 | 0.650 |" in tail
    assert "Repeated-action first plans | Infeasible executed | Unaccepted plans" in tail


def test_eval_f1_cli(tmp_path: Path, babyai_bundle: Path, held_out: Path) -> None:
    res = runner.invoke(
        app,
        [
            "eval",
            "f1",
            str(babyai_bundle),
            str(held_out),
            "--name",
            "kd-test",
            "--out",
            str(tmp_path),
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "| kd-test |" in res.output and "k+5" in res.output
    table = json.loads((tmp_path / "f1-kd-test.json").read_text())
    assert table["trajectories"] == 24 and len(table["offsets"]) == 6
    from parl.data import Dataset

    with Dataset(held_out) as ds:
        labels = ds.column("feasible")
    first = table["offsets"][0]
    assert first["positives"] == int(labels.sum())
    assert first["negatives"] == int((~labels.astype(bool)).sum()) > 0
    assert "Feasibility F1" in (tmp_path / "results.md").read_text()

    for part in ("train", "test"):
        res = runner.invoke(
            app,
            ["eval", "f1", str(babyai_bundle), str(held_out), "--setting", "key-door", "--part",
             part, "--limit", "10", "--out", str(tmp_path), "--no-progress"],
        )  # fmt: skip
        assert res.exit_code == 0, res.output
    assert (tmp_path / "f1-key-door-train.json").is_file()
    md = (tmp_path / "results.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| key-door | longer-steps"))
    assert len(row.strip("|").split("|")) == 4 + 6
    bad = runner.invoke(app, ["eval", "f1", str(babyai_bundle), str(held_out), "--part", "dev"])
    assert bad.exit_code != 0


def test_sweep_runs_on_validation_seeds(tmp_path: Path, babyai_bundle: Path) -> None:
    out = tmp_path / "sweep.json"
    args = ["eval", "sweep", str(babyai_bundle), "-s", "key-door", "--beams", "2,4"]
    res = runner.invoke(app, [*args, "--tasks", "2", "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    rows = json.loads(out.read_text())
    assert [r["beam_width"] for r in rows] == [2, 4] and all(r["tasks"] == 2 for r in rows)
    assert "| key-door | 4 | 8 | 0.5 | no | no | 0.0 | 2 |" in res.output
    assert all(r["success_ci"][0] <= r["success_rate"] <= r["success_ci"][1] for r in rows)
    assert all(r["revisit_mask"] for r in rows)  # the closed loop's default
    res = runner.invoke(app, [*args, "--tasks", "2", "--out", str(out), "--no-revisit-mask"])
    assert res.exit_code == 0, res.output
    assert [r["revisit_mask"] for r in json.loads(out.read_text())] == [True, True, False, False]
    res = runner.invoke(app, [*args, "--tasks", "2", "--out", str(out), "--distinct-actions"])
    assert res.exit_code == 0, res.output
    assert [r["distinct_actions"] for r in json.loads(out.read_text())][-3:] == [False, True, True]
    assert "| key-door | 4 | 8 | 0.5 | no | yes | 0.0 | 2 |" in res.output
    res = runner.invoke(app, [*args[:-2], "--floors", "0,0.3", "--tasks", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert [r["first_action_floor"] for r in json.loads(out.read_text())][-2:] == [0.0, 0.3]
    assert "| key-door | 16 | 8 | 0.5 | no | no | 0.3 | 2 |" in res.output
