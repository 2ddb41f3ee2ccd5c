"""The closed loop and the harness: oracle sanity, masking, failure kinds, the Rust planner."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from parl.actions import AbstractAction
from parl.envs.babyai import goal_action, make, shortest_plan, split_options
from parl.errors import BundleError, InputError
from parl.eval.harness import evaluate_bundle, evaluate_setting
from parl.eval.tasks import EVAL_SETTINGS, check_disjoint, task_seeds
from parl.planning.closed_loop import Episode, Step, failure_kind, run_episode
from parl.planning.sources import OracleSource, Proposal

SEED = 1_000_000


@pytest.fixture(scope="module")
def babyai_bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from parl.eval.random_bundle import make_random_bundle

    return make_random_bundle(tmp_path_factory.mktemp("babyai") / "bundle")


class Scripted:
    """Proposes ``script`` actions one call at a time, then defers to the oracle."""

    def __init__(self, script: list[AbstractAction | None], then_oracle: bool = True) -> None:
        self.schema = OracleSource().schema
        self.script = list(script)
        self.then_oracle = then_oracle
        self.calls: list[tuple[AbstractAction, list[AbstractAction]]] = []

    def propose(self, env, observation, goal, exclude) -> Proposal:
        self.calls.append((goal, list(exclude)))
        if self.script:
            a = self.script.pop(0)
            return Proposal((a,) if a else (), (0.9,) if a else (), 0.9, True, 0.001)
        if not self.then_oracle:
            return Proposal(())
        return OracleSource().propose(env, observation, goal, [])


def absent_object(env) -> AbstractAction:
    """A pick-up of a key colour that is not in the scene."""
    present = {(o.color, o.type) for o in env.unwrapped.grid.grid if o is not None}
    for colour in ("red", "green", "blue", "purple", "yellow", "grey"):
        if (colour, "ball") not in present:
            return AbstractAction.of("pick-up", [colour, "ball"])
    raise AssertionError("every ball is present")


def test_task_seeds_are_disjoint_from_training_collections() -> None:
    seeds = task_seeds(100)
    assert seeds == list(range(SEED, SEED + 100))
    check_disjoint({"data": {"train": {"seed": 0, "num_trajectories": 100_000}}}, seeds)
    with pytest.raises(InputError, match="overlap"):
        check_disjoint({"data": {"config": {"seed": SEED + 50, "num_trajectories": 10}}}, seeds)
    with pytest.raises(InputError):
        task_seeds(0)


@pytest.mark.parametrize("name", list(EVAL_SETTINGS))
def test_oracle_planner_succeeds_everywhere(name: str) -> None:
    result = evaluate_setting(name, OracleSource(), num_tasks=8, progress=False)
    s = result.summary()
    assert s["success_rate"] == 1.0 and s["tasks"] == 8
    assert all(v == 0 for v in s["failure_kinds"].values())
    spec = EVAL_SETTINGS[name]
    for e in result.episodes:
        assert e.end == "success" and 0 < e.steps <= 200
        assert all(st.feasible and st.progress for st in e.trace)
        assert len(e.trace) == e.plan_length  # one plan per abstract action of the shortest plan
        if spec.split == "longer-steps":
            assert e.plan_length >= 5
        else:
            assert "red key" in e.mission or any("red key" in st.action for st in e.trace)


def test_goal_is_parsed_from_the_mission() -> None:
    env = make("key-door", **split_options("longer-steps", "test"))
    source = Scripted([])
    episode = run_episode(env, SEED, source)
    assert episode.success
    assert source.calls[0][0] == goal_action(env)
    assert episode.mission == env.unwrapped.mission


def test_a_failed_action_is_masked_then_forgotten_after_progress() -> None:
    env = make("key-door", **split_options("longer-steps", "test"))
    env.reset(seed=SEED)
    bad = absent_object(env)
    source = Scripted([bad])
    episode = run_episode(env, SEED, source)
    assert episode.success
    first = episode.trace[0]
    assert first.action == str(bad) and not first.feasible and first.low_steps == 0
    assert first.reason == "no such object in the scene"
    assert source.calls[0][1] == [] and source.calls[1][1] == [bad]
    assert source.calls[2][1] == []  # the oracle's action succeeded: nothing masked any more
    assert episode.replans == len(episode.trace) - 1 == episode.plan_length


def test_failures_in_an_unchanged_state_stay_masked() -> None:
    env = make("key-door", **split_options("longer-steps", "test"))
    env.reset(seed=SEED)
    bad = absent_object(env)
    present = {(o.color, o.type) for o in env.unwrapped.grid.grid if o is not None}
    bad2 = next(
        AbstractAction.of("pick-up", [c, "box"])
        for c in ("grey", "yellow", "purple", "blue", "green", "red")
        if (c, "box") not in present
    )
    source = Scripted([bad, bad2])
    episode = run_episode(env, SEED, source)
    assert episode.success
    assert [c[1] for c in source.calls[:3]] == [[], [bad], [bad, bad2]]


def test_failure_kinds_are_recorded() -> None:
    env = make("key-door", **split_options("longer-steps", "test"))
    env.reset(seed=SEED)
    bad = absent_object(env)

    none = run_episode(env, SEED, Scripted([], then_oracle=False))
    assert (none.end, none.failure, none.success) == ("no plan", "no plan", False)

    stubborn = Scripted([bad] * 100)
    infeasible = run_episode(env, SEED, stubborn, max_actions=7)
    assert infeasible.end == "action limit" and infeasible.failure == "infeasible plan"
    assert len(infeasible.trace) == 7 and infeasible.steps == 0

    env.reset(seed=SEED)
    plan = shortest_plan(env)
    assert plan[0].verb == "pick-up"  # the key of the first locked door
    again = Scripted([plan[0]] * 10, then_oracle=False)
    twice = run_episode(env, SEED, again, max_actions=4)
    assert twice.end == "action limit" and twice.failure == "wrong plan"
    assert twice.trace[0].progress and twice.trace[1].reason == "already carried"
    assert twice.trace[1].feasible and not twice.trace[1].progress
    assert again.calls[2][1] == [plan[0]]  # a no-op is masked like a failure

    short = make("key-door", **split_options("longer-steps", "test"), max_steps=25)
    limited = run_episode(short, SEED, OracleSource())
    assert limited.end == "step limit" and limited.failure == "step limit"
    assert limited.steps == 25 and not limited.success


def test_failure_kind_rules() -> None:
    ok = Step(["a"], [0.9], True, 0.0, action="a", feasible=True, progress=True)
    detour = Step(["b"], [0.9], True, 0.0, action="b", feasible=True, progress=False)
    fail = Step(["c"], [0.9], True, 0.0, action="c", feasible=False)

    def ep(end: str, *trace: Step, success: bool = False) -> Episode:
        return Episode(0, "m", "g", 5, success=success, end=end, trace=list(trace))

    assert failure_kind(ep("success", ok, success=True)) is None
    assert failure_kind(ep("no plan", ok, Step([], [], False, 0.0))) == "no plan"
    assert failure_kind(ep("step limit", ok, ok)) == "step limit"
    assert failure_kind(ep("step limit", ok, detour)) == "wrong plan"
    assert failure_kind(ep("step limit", ok, fail, ok)) == "infeasible plan"
    assert failure_kind(ep("action limit", ok, detour)) == "wrong plan"


def test_bundle_evaluation_matches_the_reference_and_is_deterministic(babyai_bundle) -> None:
    kwargs = dict(num_tasks=3, reference=True, progress=False, beam_width=None)
    kwargs.pop("beam_width")
    first = evaluate_bundle(babyai_bundle, ["key-door"], **kwargs)[0]
    again = evaluate_bundle(babyai_bundle, ["key-door"], **kwargs)[0]
    s = first.summary()
    assert s["tasks"] == 3 and s["planning_steps"] == sum(len(e.trace) for e in first.episodes)
    assert s["reference_compared"] == s["planning_steps"] == s["reference_identical"]
    assert s["planning_time"]["count"] == s["planning_steps"]
    assert s["planning_time"]["median_ms"] <= s["planning_time"]["p95_ms"]
    assert sum(s["failure_kinds"].values()) == s["tasks"] - s["successes"]
    for e in first.episodes:
        assert e.success == (e.failure is None)
        json.dumps(e.to_json())

    def strip(result):
        return [[(st.plan, st.action, st.feasible) for st in e.trace] for e in result.episodes]

    assert strip(first) == strip(again)


def test_a_bundle_of_another_domain_is_refused(babyai_bundle, tmp_path, object_bundle) -> None:
    from parl.eval.random_bundle import make_random_bundle

    kitchen = make_random_bundle(tmp_path / "k", domain="kitchen")
    with pytest.raises(BundleError, match="'kitchen' bundle.*needs a bundle of domain 'babyai'"):
        evaluate_bundle(kitchen, ["key-door"], num_tasks=1, progress=False)
    with pytest.raises(BundleError, match="domain 'babyai'"):
        evaluate_bundle(object_bundle, ["key-door"], num_tasks=1, progress=False)
    with pytest.raises(InputError, match="unknown evaluation setting"):
        evaluate_bundle(babyai_bundle, ["key-dor"], num_tasks=1, progress=False)
