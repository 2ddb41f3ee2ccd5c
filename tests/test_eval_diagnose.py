"""``parl eval diagnose``: wrong choices classified by the two plans' scores."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from parl.cli import app
from parl.eval.diagnose import (
    CAUSES,
    StepView,
    classify,
    depth_profile,
    sequence_scores,
    verb_of,
)

runner = CliRunner()
SEARCH_MISS, PREFERS_WRONG, UNDERRATES = CAUSES


@pytest.fixture(scope="module")
def babyai_bundle(tmp_path_factory) -> Path:
    from parl.eval.random_bundle import make_random_bundle

    return make_random_bundle(tmp_path_factory.mktemp("babyai") / "bundle")


@pytest.mark.parametrize(
    ("chosen", "accepted", "chosen_len", "true", "true_len", "cause"),
    [
        (0.3, False, 3, 0.95, 6, SEARCH_MISS),  # the true plan is accepted-grade, nothing accepted
        (0.99, True, 8, 0.995, 6, SEARCH_MISS),  # both accepted; shortest-first wanted the true one
        (0.99, True, 4, 0.995, 6, PREFERS_WRONG),  # a shorter wrong plan passes the threshold
        (0.95, True, 6, 0.2, 6, PREFERS_WRONG),  # the true plan is rated infeasible
        (0.1, False, 3, 0.6, 6, SEARCH_MISS),  # neither accepted, the true one scores higher
        (0.6, False, 3, 0.1, 6, UNDERRATES),  # neither accepted, the chosen one scores higher
    ],
)
def test_classify(chosen, accepted, chosen_len, true, true_len, cause) -> None:
    assert classify(chosen, accepted, chosen_len, true, true_len, threshold=0.9) == cause


def test_depth_profile_pools_true_steps_by_depth() -> None:
    def view(plan: list[str], scores: list[float]) -> StepView:
        return StepView(0, 0, False, [], 0.0, False, plan, scores, None)

    views = [
        view(["(pick-up red key)", "(open red door)", "(pick-up blue key)"], [0.9, 0.2, 0.1]),
        view(["(open red door)", "(pick-up blue key)"], [0.7, 0.8]),
        view([], []),
    ]
    rows = depth_profile(views, threshold=0.5)
    assert [r["depth"] for r in rows] == [0, 1, 2]
    assert [r["steps"] for r in rows] == [2, 2, 1]
    assert [r["mean"] for r in rows] == [0.8, 0.5, 0.1]
    assert [r["below_threshold"] for r in rows] == [0.0, 0.5, 1.0]
    # per verb: depth 1 holds one open scored 0.2 and one pick-up scored 0.8
    assert rows[1]["verbs"] == {
        "open": {"steps": 1, "mean": 0.2, "below_threshold": 1.0},
        "pick-up": {"steps": 1, "mean": 0.8, "below_threshold": 0.0},
    }
    assert list(rows[2]["verbs"]) == ["pick-up"]
    assert verb_of("(pick-up red key)") == "pick-up" and verb_of("()") == ""


def test_sequence_scores_reproduce_the_planner_s_own_step_scores(babyai_bundle: Path) -> None:
    from parl.envs.babyai import goal_action, make
    from parl.planner import Planner
    from parl.planning.onnx_model import OnnxModel

    planner = Planner(babyai_bundle)
    model = OnnxModel(planner.bundle, threads=1)
    env = make("key-door")
    compared = 0
    for seed in range(4):
        env.reset(seed=seed)
        obs = env.unwrapped.last_obs.astype(np.float32)
        plan = planner.plan(obs, goal_action(env.unwrapped))
        if plan.found:
            got = sequence_scores(model, planner.schema, obs, plan.actions)
            np.testing.assert_allclose(got, plan.scores, atol=1e-5)
            compared += 1
    assert compared >= 1


def test_diagnose_cli_classifies_every_wrong_choice(tmp_path: Path, babyai_bundle: Path) -> None:
    out = tmp_path / "diag.json"
    args = ["eval", "diagnose", str(babyai_bundle), "-s", "key-door", "--tasks", "2"]
    res = runner.invoke(app, [*args, "--beam", "4", "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    result = json.loads(out.read_text())
    rows = result["rows"]
    assert result["steps"] == len(rows) > 0 and set(result["causes"]) == set(CAUSES)
    wrong = [r for r in rows if not r["progress"]]
    assert sum(result["causes"].values()) == result["wrong_choices"] == len(wrong)
    assert all(r["cause"] in CAUSES for r in wrong)
    assert all(r["cause"] is None for r in rows if r["progress"])
    for r in rows:  # the true plan is the symbolic planner's, scored step by step
        assert len(r["true_scores"]) == len(r["true_plan"]) > 0
        assert all(0.0 <= s <= 1.0 for s in r["true_scores"])
    assert "| search miss |" in res.output
    profile = result["true_plan_by_depth"]  # every true step counted once, at its depth
    assert sum(r["steps"] for r in profile) == sum(len(r["true_scores"]) for r in rows)
    assert "| True plan step at depth |" in res.output
