"""The Rust planner against the numpy reference, batching, threads and the public API."""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading

import numpy as np
import pytest

import parl
from parl.bundle import load_bundle
from parl.planning.onnx_model import OnnxModel
from parl.planning.reference import reference_plan


def random_observations(bundle, n: int, seed: int):
    rng = np.random.default_rng(seed)
    if bundle.num_objects:
        obs = rng.normal(size=(n, *bundle.observation_shape)).astype(np.float32)
        counts = rng.integers(2, bundle.num_objects + 1, size=(n, 1))
        return obs, np.arange(bundle.num_objects)[None] < counts
    return rng.integers(0, 6, size=(n, *bundle.observation_shape)).astype(np.float32), None


def reference_for(bundle, model: OnnxModel, latent, mask, goal, **settings):
    table = np.asarray(bundle.schema.token_table, dtype=np.int64)
    goal_mask = bundle.schema.goal_mask(goal)
    every = model.feasibility_all if bundle.has_all_actions else None
    return reference_plan(
        model.feasibility,
        model.transition,
        table,
        latent,
        goal_mask,
        mask=mask,
        feasibility_all=every,
        **settings,
    )


@pytest.mark.parametrize("kind", ["grid", "object"])
def test_rust_matches_the_reference_on_50_roots(kind, fixture_bundles) -> None:
    bundle = load_bundle(fixture_bundles[kind])
    planner, model = parl.load(bundle.path), OnnxModel(bundle)
    obs, masks = random_observations(bundle, 50, seed=7)
    latents = model.encode(obs, masks)
    rng = np.random.default_rng(3)
    actions = bundle.schema.actions
    found = 0
    for i in range(50):
        goal = actions[rng.integers(len(actions))]
        settings = {
            "beam_width": int(rng.choice([1, 4, 8])),
            "horizon": int(rng.choice([2, 3, 4])) if kind == "object" else int(rng.choice([3, 5])),
            "max_batch": int(rng.choice([64, 256])),
            "transition_batch": int(rng.choice([1, 3, 256])),
            "accept_threshold": float(rng.choice([0.3, 0.6, 0.95])),
            "exhaustive": bool(i % 2),
            "dedupe": bool(i % 3 == 0),
            "prune": bool(i % 5),
            "distinct_actions": bool(i % 4 == 1),
            "first_action_floor": float(rng.choice([0.0, 0.0, 0.3, 0.6])),
        }
        mask = None if masks is None else masks[i]
        ours = planner.plan(obs[i], goal, mask=mask, **settings)
        ref = reference_for(bundle, model, latents[i], mask, goal, **settings)
        assert list(ours.indices) == ref.actions, (i, settings)
        np.testing.assert_allclose(ours.scores, ref.scores, atol=1e-5)
        assert abs(ours.score - ref.score) <= 1e-5
        assert ours.stats["evaluations"] == ref.evaluations
        assert ours.stats["transitions"] <= ref.transitions
        assert max(ours.stats["transition_batches"], default=0) <= settings["transition_batch"]
        found += ours.found
    assert found > 25


def test_dedupe_matches_the_reference_on_real_states_and_merges_nodes() -> None:
    """On the trained default bundle many feasible pick-ups lead to the same abstract state, so
    merged nodes occur; the Rust search and the reference still choose identical plans, with and
    without ``distinct_actions`` (which then leaves no plan naming an action twice) and a
    first-action floor (no plan then starts below it)."""
    from parl.envs.babyai import goal_action, make
    from parl.models.shipped import DEFAULT_MODEL, resolve_bundle

    path = resolve_bundle(DEFAULT_MODEL)
    bundle = load_bundle(path)
    planner, model = parl.load(path), OnnxModel(bundle)
    env = make("key-door", min_plan_length=5)
    merged = repeated = 0
    for seed in range(6):
        env.reset(seed=seed)
        obs = env.unwrapped.last_obs.astype(np.float32)
        goal = goal_action(env.unwrapped)
        latent = model.encode(obs[None])[0]
        for beam, distinct, floor in itertools.product((2, 8), (False, True), (0.0, 0.9)):
            settings = {"beam_width": beam, "horizon": 8, "max_batch": 256}
            settings.update(accept_threshold=0.99, exhaustive=False, dedupe=True)
            settings.update(distinct_actions=distinct, first_action_floor=floor)
            ours = planner.plan(obs, goal, **settings)
            ref = reference_for(bundle, model, latent, None, goal, **settings)
            assert list(ours.indices) == ref.actions, (seed, beam, distinct, floor)
            assert not ours.found or ours.scores[0] >= floor
            np.testing.assert_allclose(ours.scores, ref.scores, atol=1e-5)
            repeats = len(set(ours.indices)) < len(ours.indices)
            assert not (distinct and repeats)
            repeated += repeats
            merged += ours.stats["duplicates"]
    assert merged > 0
    assert repeated > 0  # without distinct_actions this model's plans do repeat actions


def test_plan_batch_equals_plans_one_by_one(grid_bundle, object_bundle) -> None:
    for path in (grid_bundle, object_bundle):
        planner = parl.load(path)
        obs, masks = random_observations(planner.bundle, 6, seed=11)
        goals = [planner.schema.actions[(7 * i) % len(planner.schema.actions)] for i in range(6)]
        excludes = [[planner.schema.actions[0]] if i % 2 else [] for i in range(6)]
        together = planner.plan_batch(
            obs, goals, masks=masks, excludes=excludes, beam_width=6, horizon=3, max_batch=128
        )
        for i in range(6):
            alone = planner.plan(
                obs[i],
                goals[i],
                mask=None if masks is None else masks[i],
                exclude=excludes[i],
                beam_width=6,
                horizon=3,
                max_batch=128,
            )
            assert alone.actions == together[i].actions
            np.testing.assert_allclose(alone.scores, together[i].scores, atol=1e-5)


def test_excluded_first_actions_are_never_chosen(grid_bundle) -> None:
    planner = parl.load(grid_bundle)
    obs, _ = random_observations(planner.bundle, 10, seed=5)
    goal = parl.AbstractAction.of("open", "blue door")
    for o in obs:
        first = planner.plan(o, goal, beam_width=4, horizon=4)
        assert first.found
        again = planner.plan(o, goal, beam_width=4, horizon=4, exclude=[first.actions[0]])
        assert not again.found or again.actions[0] != first.actions[0]


def test_two_threads_get_the_same_plans_as_one(grid_bundle) -> None:
    planner = parl.load(grid_bundle)
    obs, _ = random_observations(planner.bundle, 8, seed=2)
    goals = [planner.schema.actions[i * 3] for i in range(8)]
    settings = {"beam_width": 8, "horizon": 5, "accept_threshold": 0.9}
    serial = [planner.plan(o, g, **settings).indices for o, g in zip(obs, goals, strict=True)]
    results: dict[int, list] = {0: [], 1: []}

    def work(t: int) -> None:
        for o, g in zip(obs, goals, strict=True):
            results[t].append(planner.plan(o, g, **settings).indices)

    threads = [threading.Thread(target=work, args=(t,)) for t in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results[0] == serial and results[1] == serial


def test_goals_as_actions_patterns_words_and_tokens(grid_bundle) -> None:
    planner = parl.load(grid_bundle)
    obs, _ = random_observations(planner.bundle, 1, seed=0)
    action = parl.AbstractAction.of("pick-up", "red key")
    by_action = planner.plan(obs[0], action)
    assert planner.plan(obs[0], ["pick-up", "red", "key"]).actions == by_action.actions
    tokens = planner.schema.tokens(action)
    assert planner.plan(obs[0], tokens).actions == by_action.actions
    assert planner.plan(obs[0], "Pick up the red key.").actions == by_action.actions
    with pytest.raises(parl.UnknownWordError, match="'crimson'"):
        planner.plan(obs[0], "pick up the crimson key")
    pattern = planner.plan(obs[0], parl.AbstractAction.of("pick-up", "key"), horizon=3)
    assert pattern.found and pattern.actions[-1].verb == "pick-up"
    assert "key" in pattern.actions[-1].args[0]


def test_plan_is_readable_and_one_off_api_works(grid_bundle) -> None:
    obs, _ = random_observations(load_bundle(grid_bundle), 1, seed=4)
    plan = parl.plan(obs[0], parl.AbstractAction.of("open", "red door"), model=grid_bundle)
    text = str(plan)
    assert "(open red door)" in text and "feasibility" in text
    assert plan.score == min(plan.scores)
    assert set(plan.stats) >= {"evaluations", "model_seconds", "total_seconds"}
    assert plan.stats["model_seconds"] <= plan.stats["total_seconds"]


def test_import_works_from_another_directory(tmp_path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", "import parl, parl._core; print(parl.Planner.__name__)"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "Planner"


def test_reference_clamps_rounding_past_one_and_rejects_real_errors() -> None:
    table = np.asarray([[1, 0], [2, 0]], np.int64)
    goal = np.asarray([False, True])

    def constant(value):
        return lambda latents, actions, masks: np.full(len(latents), value, np.float32)

    def same(latents, actions, masks):
        return latents

    plan = reference_plan(constant(1.0000001), same, table, np.zeros(3, np.float32), goal)
    assert plan.actions == [1] and plan.scores == [1.0]
    for bad in (np.nan, 1.01, -0.01):
        with pytest.raises(ValueError, match="not a probability"):
            reference_plan(constant(bad), same, table, np.zeros(3, np.float32), goal)
