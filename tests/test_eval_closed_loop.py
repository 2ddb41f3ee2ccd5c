"""The runner and the harness: oracle sanity, masking, failure kinds, the open loop, the shares,
Wilson intervals, settings from the bundle, the Rust planner."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from parl.actions import AbstractAction
from parl.envs.babyai import goal_action, make, shortest_plan, split_options
from parl.errors import BundleError, InputError
from parl.eval.harness import evaluate_bundle, evaluate_setting, repeats_an_action, summarise
from parl.eval.intervals import wilson
from parl.eval.tasks import (
    DEFAULT_TASKS,
    EVAL_SETTINGS,
    TEST_SEED,
    VALIDATION_SEED,
    check_disjoint,
    task_seeds,
)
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


class PlanOnce:
    """Proposes ``plan`` (then nothing) and counts its calls."""

    def __init__(self, plan: list[AbstractAction], accepted: bool = True) -> None:
        self.schema = OracleSource().schema
        self.plan, self.accepted, self.calls = tuple(plan), accepted, 0

    def propose(self, env, observation, goal, exclude) -> Proposal:
        self.calls += 1
        plan = self.plan if self.calls == 1 else ()
        return Proposal(plan, (0.9,) * len(plan), 0.9 if plan else 0.0, self.accepted, 0.002)


def absent_object(env) -> AbstractAction:
    """A pick-up of a key colour that is not in the scene."""
    present = {(o.color, o.type) for o in env.unwrapped.grid.grid if o is not None}
    for colour in ("red", "green", "blue", "purple", "yellow", "grey"):
        if (colour, "ball") not in present:
            return AbstractAction.of("pick-up", [colour, "ball"])
    raise AssertionError("every ball is present")


def test_task_seeds_are_disjoint_from_training_collections() -> None:
    seeds = task_seeds()
    assert DEFAULT_TASKS == 500 and seeds == list(range(SEED, SEED + 500))
    assert TEST_SEED + DEFAULT_TASKS <= VALIDATION_SEED  # test and validation tasks never meet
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


def test_failures_stay_masked_when_the_executor_moved_before_failing() -> None:
    from parl.envs.babyai import Execution, execute

    env = make("key-door", **split_options("longer-steps", "test"))
    env.reset(seed=SEED)
    bad = absent_object(env)
    bad2 = AbstractAction.of("open", ["grey", "door"])  # fails under this executor

    def wanders_then_fails(env, action, record=False):
        if action not in (bad, bad2):
            return execute(env, action)
        env.step(0)  # turns left: a new state, as a learned policy moves before it gives up
        result = Execution(success=False, reason="the policy gave up (done before the action was)")
        result.actions.append(0)
        return result

    source = Scripted([bad, bad2, bad])
    episode = run_episode(env, SEED, source, executor=wanders_then_fails)
    assert [c[1] for c in source.calls[:4]] == [[], [bad], [bad, bad2], [bad, bad2, bad]]
    assert episode.trace[0].low_steps == 1 and not episode.trace[0].feasible
    assert episode.success  # the oracle's first effect clears the masks, and it carries on
    assert source.calls[4][1] == []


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


def test_open_loop_runs_the_first_plan_to_its_end() -> None:
    env = make("key-door", **split_options("longer-steps", "test"))
    env.reset(seed=SEED)
    plan = shortest_plan(env)
    source = PlanOnce(plan[:2])
    episode = run_episode(env, SEED, source, replan=False)
    assert source.calls == 1 and episode.replans == 0
    assert [s.action for s in episode.trace] == [str(a) for a in plan[:2]]
    assert [s.planned for s in episode.trace] == [True, False]
    assert episode.trace[1].plan == [str(plan[1])]  # the rest of the first plan
    assert episode.trace[1].seconds == 0.0 and episode.trace[0].seconds == 0.002
    assert all(s.feasible and s.progress for s in episode.trace)
    assert (episode.end, episode.failure, episode.success) == ("plan ended", "wrong plan", False)

    whole = run_episode(env, SEED, PlanOnce(plan), replan=False)
    assert whole.success and whole.end == "success" and len(whole.trace) == len(plan)


def test_open_loop_stops_at_the_first_failed_action() -> None:
    env = make("key-door", **split_options("longer-steps", "test"))
    env.reset(seed=SEED)
    plan = shortest_plan(env)
    bad = absent_object(env)
    episode = run_episode(env, SEED, PlanOnce([plan[0], bad, *plan[1:]]), replan=False)
    assert [s.action for s in episode.trace] == [str(plan[0]), str(bad)]
    assert episode.trace[0].feasible and not episode.trace[1].feasible
    assert (episode.end, episode.failure) == ("action failed", "infeasible plan")
    # the same plan in closed loop: the failed action is masked and the oracle finishes
    closed = run_episode(env, SEED, Scripted([plan[0], bad]))
    assert closed.success and closed.replans == len(closed.trace) - 1


def test_open_loop_on_a_bundle_ends_at_the_plans_end_or_first_failure(babyai_bundle) -> None:
    result = evaluate_bundle(
        babyai_bundle, ["key-door"], num_tasks=4, replan=False, search={"beam_width": 4},
        progress=False,
    )[0]  # fmt: skip
    assert result.to_json()["mode"] == "open loop"
    for e in result.episodes:
        first = e.trace[0]
        assert [s.planned for s in e.trace] == [True] + [False] * (len(e.trace) - 1)
        assert [s.action for s in e.trace] == first.plan[: len(e.trace)]
        failed = [i for i, s in enumerate(e.trace) if not s.feasible and not s.cut_off]
        if e.end == "action failed":
            assert failed == [len(e.trace) - 1]
        else:
            assert not failed
            assert e.end in ("success", "step limit") or len(e.trace) == len(first.plan)
    s = result.summary()
    assert s["planning_steps"] == s["tasks"] == 4 and s["mean_replans"] == 0.0


def test_a_plan_below_the_threshold_is_executed() -> None:
    env = make("key-door", **split_options("longer-steps", "test"))
    env.reset(seed=SEED)
    plan = shortest_plan(env)
    episode = run_episode(env, SEED, PlanOnce(plan, accepted=False), replan=False)
    assert episode.success and not episode.trace[0].accepted


def test_repeated_actions_anywhere_in_a_plan() -> None:
    assert repeats_an_action(["(pick-up red key)", "(pick-up red key)"])
    assert repeats_an_action(["(open red door)", "(pick-up red key)", "(open red door)"])
    assert not repeats_an_action(["(pick-up red key)", "(open red door)", "(pick-up blue key)"])
    assert not repeats_an_action([])


def test_the_shares_count_first_plans_executed_actions_and_searches() -> None:
    def step(plan, accepted=True, feasible=True, planned=True, cut_off=False) -> Step:
        action = plan[0] if plan else ""
        return Step(plan, [0.9] * len(plan), accepted, 0.001, action=action, feasible=feasible,
                    planned=planned, cut_off=cut_off)  # fmt: skip

    episodes = [
        Episode(0, "m", "g", 2, success=True, trace=[step(["a", "b", "a"]), step(["b"])]),
        Episode(1, "m", "g", 2, trace=[step(["c"], accepted=False, feasible=False), step([])]),
        Episode(2, "m", "g", 2, trace=[step(["d", "e"]), step(["e"], False, planned=False),
                                       step(["f"], cut_off=True, feasible=False, planned=False)]),
        Episode(3, "m", "g", 2, trace=[step([])]),
    ]  # fmt: skip
    s = summarise(episodes, 0.9)
    assert (s["first_plans"], s["repeated_action_plans"], s["repeated_action_share"]) == (
        3,
        1,
        0.333,
    )
    # executed: a, b, c (infeasible), d, e; f was cut off by the step limit
    assert (s["executed_actions"], s["infeasible_executions"], s["infeasible_share"]) == (5, 1, 0.2)
    # searches that found a plan: 0:2, 1:1, 2:1 (the open-loop rest is no search)
    assert (s["found_plans"], s["unaccepted_plans"], s["unaccepted_share"]) == (4, 1, 0.25)
    assert s["planning_steps"] == 6 and s["success_rate"] == 0.25
    assert s["success_ci"] == [round(b, 3) for b in wilson(1, 4)]


def test_wilson_interval_known_values() -> None:
    assert wilson(81, 263) == pytest.approx((0.2553, 0.3662), abs=5e-5)  # Newcombe (1998)
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=5e-5)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=5e-5)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=5e-5)
    assert wilson(475, 500, z=2.576)[0] < wilson(475, 500)[0]  # 99% is wider than 95%
    with pytest.raises(ValueError):
        wilson(3, 2)


def test_search_settings_come_from_the_bundle_unless_given(babyai_bundle, tmp_path) -> None:
    import shutil

    import parl

    stored = tmp_path / "stored"
    shutil.copytree(babyai_bundle, stored)
    manifest = json.loads((stored / "manifest.json").read_text())
    manifest["search"] = {
        "beam_width": 3,
        "accept_threshold": 0.7,
        "dedupe": True,
        "distinct_actions": True,
    }
    (stored / "manifest.json").write_text(json.dumps(manifest))
    expected = parl.load(stored).settings.as_dict()
    assert expected["beam_width"] == 3  # the planner reads the manifest's search settings
    assert expected["distinct_actions"]

    kwargs = dict(num_tasks=1, progress=False)
    as_stored = evaluate_bundle(stored, ["key-door"], **kwargs)[0].search
    assert as_stored == {**expected, "threads": 1}
    given = {"beam_width": 5, "horizon": None, "dedupe": False, "distinct_actions": False}
    mixed = evaluate_bundle(stored, ["key-door"], search=given, threads=2, **kwargs)[0].search
    assert mixed == {**expected, **given, "horizon": expected["horizon"], "threads": 2}


@pytest.mark.parametrize("open_loop", [False, True])
def test_many_envs_side_by_side_give_the_one_by_one_episodes(open_loop) -> None:
    """``envs > 1`` (two halves taking turns, each planned in one batched call) gives every
    episode the one-by-one loop gives, in seed order, with more seeds than envs; bad counts and
    sources that cannot batch are refused."""
    import parl
    from parl.planning.sources import BundleSource

    source = BundleSource(parl.load("babyai/key-door"))

    def run(envs: int):
        result = evaluate_setting(
            "key-door", source, num_tasks=7, seed=1_100_000, progress=False,
            replan=not open_loop, envs=envs,
        )  # fmt: skip
        return [
            (e.seed, [(s.plan, s.action, s.feasible) for s in e.trace]) for e in result.episodes
        ]

    one = run(1)
    assert [s for s, _ in one] == list(range(1_100_000, 1_100_007))
    assert run(3) == one and run(16) == one
    with pytest.raises(InputError, match="envs must be an integer"):
        evaluate_setting("key-door", source, num_tasks=1, progress=False, envs=0)
    with pytest.raises(InputError, match="cannot plan many episodes"):
        evaluate_setting("key-door", OracleSource(), num_tasks=1, progress=False, envs=2)


class KeyOrBox:
    """On Key-Door's first test task: picks up the key, else the red box (whichever is not
    masked), else asks the oracle (or, without ``oracle``, proposes nothing); records each
    request's abstract state and masks."""

    schema = OracleSource().schema

    def __init__(self, oracle: bool = True) -> None:
        self.env = make("key-door", **split_options("longer-steps", "test"))
        self.env.reset(seed=SEED)
        self.key = shortest_plan(self.env.unwrapped)[0]
        self.box = AbstractAction.of("pick-up", ["red", "box"])
        self.oracle = oracle
        self.calls: list[tuple[bytes, list[AbstractAction]]] = []

    def propose(self, env, observation, goal, exclude) -> Proposal:
        from parl.planning.closed_loop import abstract_state

        self.calls.append((abstract_state(observation), list(exclude)))
        for a in (self.key, self.box):
            if a not in exclude:
                return Proposal((a,), (0.9,), 0.9, True, 0.001)
        return OracleSource().propose(env, observation, goal, []) if self.oracle else Proposal(())


def test_a_revisited_state_masks_what_was_done_there_before() -> None:
    """With revisit masks (the default) every plan request at a state the episode came back to
    masks the actions executed from it before; without them, nothing but failed actions is
    masked, and a source that cycles between two pick-ups cycles."""

    def run(revisit: bool | None) -> tuple[KeyOrBox, list[str]]:
        source = KeyOrBox()
        flag = {} if revisit is None else {"revisit_mask": revisit}
        episode = run_episode(source.env, SEED, source, max_actions=12, **flag)
        return source, [s.action for s in episode.trace]

    source, actions = run(True)
    assert run(None)[1] == actions  # on by default
    revisits = 0
    for i, (state, exclude) in enumerate(source.calls):
        before = {actions[j] for j in range(i) if source.calls[j][0] == state}
        assert before <= {str(a) for a in exclude}, i
        revisits += bool(before)
    assert revisits >= 2 and "(open red door)" in actions  # the oracle took over at a revisit
    source, actions = run(False)
    assert set(actions) == {str(source.key), str(source.box)}  # it only cycles
    assert any(
        source.calls[j][0] == state and not exclude
        for i, (state, exclude) in enumerate(source.calls)
        for j in range(i)
    )


def test_the_abstract_state_ignores_only_which_way_the_agent_faces() -> None:
    from parl.envs.babyai.observation import AGENT_IDX
    from parl.planning.closed_loop import abstract_state

    env = make("key-door", **split_options("longer-steps", "test"))
    obs = env.reset(seed=SEED)[0]
    x, y = map(int, np.argwhere(obs[..., 0] == AGENT_IDX)[0])
    moved = obs.copy()
    moved[x, y] = (1, 0, 0, *obs[x, y, 3:])  # the agent steps off its cell, turned
    moved[x + 1, y] = (AGENT_IDX, 0, 3, *obs[x, y, 3:])
    assert abstract_state(moved) != abstract_state(obs)  # where it stands is kept
    turned = obs.copy()
    turned[x, y, 2] = (obs[x, y, 2] + 1) % 4
    assert abstract_state(turned) == abstract_state(obs)
    carrying = obs.copy()
    carrying[..., 3] = 5
    assert abstract_state(carrying) != abstract_state(obs)


def test_revisit_masks_yield_when_they_leave_no_plan() -> None:
    """A source with two plans only, both masked at a revisited state: the loop plans again with
    the failed actions masked alone and goes on, where it would have ended with no plan."""
    source = KeyOrBox(oracle=False)
    key, box = source.key, source.box
    episode = run_episode(source.env, SEED, source, max_actions=8)
    assert episode.end == "action limit" and len(episode.trace) == 8
    lifted = [s for s in episode.trace if s.info.get("revisit_masks_lifted")]
    assert lifted and all(s.action in (str(key), str(box)) for s in lifted)
    # each lift is a request masking both, then one masking only what changed nothing
    masks = [exclude for _, exclude in source.calls]
    pairs = list(zip(masks, masks[1:], strict=False))
    assert sum(set(a) == {key, box} and set(b) < set(a) for a, b in pairs) == len(lifted)
