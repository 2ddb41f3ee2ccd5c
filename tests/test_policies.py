"""The learned low-level policy: samples, behaviour cloning, export, closed-loop execution."""

from __future__ import annotations

import json
import time
from collections import Counter

import numpy as np
import pytest
import torch
from minigrid.core.actions import Actions

from parl.data.collect import CollectConfig, collect
from parl.data.dataset import Dataset
from parl.envs.babyai import SCHEMA, make, shortest_plan
from parl.envs.babyai.rules import action_codes, feasibility
from parl.errors import BundleError, InputError
from parl.eval.tasks import VALIDATION_SEED, eval_setting
from parl.planning.closed_loop import run_episode
from parl.planning.sources import OracleSource
from parl.policies.bc import BCConfig, load_checkpoint, policy_from_checkpoint, save_checkpoint
from parl.policies.bc import train as train_policy
from parl.policies.export import export_policy
from parl.policies.film import FiLMConfig, FiLMPolicy
from parl.policies.runtime import PolicyExecutor, load_policy
from parl.policies.samples import DONE, low_level_samples, split_by_trajectory
from parl.policies.skills import skill_success


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("policy-data") / "kd"
    options = {"min_plan_length": 1, "max_plan_length": 1}
    collect(path, CollectConfig("key-door", 40, seed=7, options=options), 1, progress=False)
    return path


@pytest.fixture(scope="module")
def tiny_policy(tiny_dataset, tmp_path_factory):
    """A policy trained to fit the tiny dataset, and its exported bundle."""
    run = tmp_path_factory.mktemp("policy-run")
    cfg = BCConfig(
        name="tiny",
        dataset=str(tiny_dataset),
        out_dir=str(run),
        epochs=60,
        batch_size=32,
        lr=2e-3,
        val_fraction=0.1,
        progress=False,
        model=FiLMConfig(channels=16, hidden=128),
    )
    last = train_policy(cfg)
    bundle = run / "bundle"
    export_policy(last, bundle)
    return last, bundle


def test_samples_label_every_low_step_and_end_each_segment_with_done(tiny_dataset):
    s = low_level_samples(tiny_dataset)
    with Dataset(tiny_dataset) as ds:
        trajectories = list(ds)
    steps = sum(t.num_steps for t in trajectories)
    actions = sum(len(t.actions) for t in trajectories)
    assert len(s) == steps + actions  # one done sample per abstract action
    assert s.observations.shape[1:] == (13, 13, 5) and s.observations.dtype == np.uint8
    assert int((s.targets == DONE).sum()) == actions  # the controller never emits done itself
    t = trajectories[0]
    rows = np.flatnonzero(s.trajectory == 0)
    lo, hi = int(t.segments[0]), int(t.segments[1])
    np.testing.assert_array_equal(s.targets[rows[: hi - lo]], t.low_actions[lo:hi])
    np.testing.assert_array_equal(s.observations[rows[hi - lo]], t.states[1])
    assert s.targets[rows[hi - lo]] == DONE
    assert (s.tokens[rows[: hi - lo + 1]] == SCHEMA.tokens(t.actions[0])).all()
    train, val = split_by_trajectory(s, 0.2, 0)
    assert not set(s.trajectory[train]) & set(s.trajectory[val]) and len(val) > 0


def test_stop_samples_label_infeasible_actions_on_scene_objects_done(tiny_dataset):
    plain = low_level_samples(tiny_dataset)
    s = low_level_samples(tiny_dataset, stop_actions=2, seed=3)
    extra = len(s) - len(plain)
    assert extra > 0
    assert int((s.targets == DONE).sum()) == int((plain.targets == DONE).sum()) + extra
    codes = action_codes(SCHEMA)
    index = {tuple(SCHEMA.tokens(a)): i for i, a in enumerate(SCHEMA.actions)}

    def done_rows(x):
        rows = np.flatnonzero(x.targets == DONE)
        return Counter((x.observations[r].tobytes(), tuple(x.tokens[r])) for r in rows)

    added = done_rows(s) - done_rows(plain)
    assert sum(added.values()) == extra
    for obs, tokens in added:
        state = np.frombuffer(obs, np.uint8).reshape(s.observations.shape[1:])
        i = index[tokens]
        assert not feasibility(state, codes)[i]  # the rules find it infeasible there
        is_open, colour, kind = codes[i]
        assert ((state[..., 0] == kind) & (state[..., 1] == colour)).any()  # on a scene object
    again = low_level_samples(tiny_dataset, stop_actions=2, seed=3)
    np.testing.assert_array_equal(again.tokens, s.tokens)  # deterministic by seed


def test_stop_labels_also_at_drawn_states_inside_segments(tiny_dataset):
    plain = low_level_samples(tiny_dataset)
    start_only = low_level_samples(tiny_dataset, stop_actions=2, seed=3)
    again = low_level_samples(tiny_dataset, stop_actions=2, seed=3, stop_states=1)
    np.testing.assert_array_equal(again.tokens, start_only.tokens)  # 1 = the segment start only
    s = low_level_samples(tiny_dataset, stop_actions=2, seed=3, stop_states=4)
    assert int((s.targets != DONE).sum()) == int((plain.targets != DONE).sum())
    codes = action_codes(SCHEMA)
    index = {tuple(SCHEMA.tokens(a)): i for i, a in enumerate(SCHEMA.actions)}

    def done_states(x):
        return {x.observations[r].tobytes() for r in np.flatnonzero(x.targets == DONE)}

    moved = done_states(s) - done_states(start_only)  # neither a segment start nor an end
    assert moved
    for r in np.flatnonzero(s.targets == DONE):
        if s.observations[r].tobytes() in moved:
            assert not feasibility(s.observations[r], codes)[index[tuple(s.tokens[r])]]


def test_behaviour_cloning_fits_a_tiny_dataset(tiny_policy):
    last, _ = tiny_policy
    history = load_checkpoint(last)["history"]
    assert history[-1]["train_loss"] < 0.5 * history[0]["train_loss"]
    ckpt = load_checkpoint(last)
    model = policy_from_checkpoint(ckpt)
    s = low_level_samples(ckpt["config"]["dataset"])
    with torch.no_grad():
        pred = model(torch.as_tensor(s.observations), torch.as_tensor(s.tokens)).argmax(1)
    assert float((pred.numpy() == s.targets).mean()) > 0.9


def test_training_resumes_where_it_stopped(tiny_dataset, tmp_path):
    cfg = BCConfig(
        name="r",
        dataset=str(tiny_dataset),
        out_dir=str(tmp_path / "r"),
        epochs=3,
        progress=False,
        max_trajectories=10,
        model=FiLMConfig(channels=8, hidden=16, dilations=(1, 2)),
    )
    whole = load_checkpoint(train_policy(cfg))
    split_cfg = BCConfig(**{**cfg.__dict__, "out_dir": str(tmp_path / "s")})
    train_policy(split_cfg, stop_after=2)
    resumed = load_checkpoint(train_policy(split_cfg, resume=True))
    assert resumed["epoch"] == 3
    for k, v in whole["model"].items():
        torch.testing.assert_close(resumed["model"][k], v)


def test_export_matches_torch(tiny_policy):
    last, bundle = tiny_policy
    model = policy_from_checkpoint(load_checkpoint(last))
    policy = load_policy(bundle)
    manifest = json.loads((bundle / "policy.json").read_text())
    assert manifest["parity_max_abs"] <= 1e-4 * manifest["parity_logit_scale"]
    assert manifest["supervision"] == ["a"]
    env = make("key-door")
    obs = []
    for seed in range(4):
        env.reset(seed=seed)
        obs.append(env.unwrapped.last_obs.astype(np.float32))
    obs = np.stack(obs)
    tokens = np.asarray([SCHEMA.tokens(a) for a in SCHEMA.actions[:4]], np.int64)
    with torch.no_grad():
        want = model(torch.as_tensor(obs), torch.as_tensor(tokens)).numpy()
    np.testing.assert_allclose(policy.logits(obs, tokens), want, atol=1e-4)


def test_the_fitted_policy_executes_training_actions(tiny_policy, tiny_dataset):
    _, bundle = tiny_policy
    executor = PolicyExecutor(bundle)
    env = make("key-door", min_plan_length=1, max_plan_length=1)
    with Dataset(tiny_dataset) as ds:
        seeds = [t.seed for t in ds if t.success and not t.failure][:10]
    done = 0
    for seed in seeds:
        env.reset(seed=seed)
        plan = shortest_plan(env.unwrapped)
        result = executor(env, plan[0])
        done += result.success
    assert done >= 7, f"the fitted policy executed {done}/10 of its training actions"


def _checkpoint(path, model: FiLMPolicy) -> None:
    save_checkpoint(
        path,
        {
            "kind": "low-level",
            "model_config": model.cfg.to_json(),
            "vocabulary": list(SCHEMA.vocabulary),
            "config": {},
            "data": {},
            "epoch": 0,
            "model": model.state_dict(),
            "history": [],
            "train_seconds": 0.0,
        },
    )


@pytest.mark.parametrize("head", ["flatten", "agent"])
def test_both_heads_export_to_onnx_that_matches_torch_on_real_states(tmp_path, head):
    torch.manual_seed(0)
    model = FiLMPolicy(FiLMConfig(head=head, channels=8, hidden=16, propagation_steps=12)).eval()
    _checkpoint(tmp_path / "p.pt", model)
    policy = load_policy(export_policy(tmp_path / "p.pt", tmp_path / "b").parent)
    env = make("two-corridors")
    obs, tokens = [], []
    for seed in range(6):
        env.reset(seed=seed)
        obs.append(env.unwrapped.last_obs.astype(np.float32))
        tokens.append(SCHEMA.tokens(SCHEMA.actions[seed]))
    obs, tokens = np.stack(obs), np.asarray(tokens, np.int64)
    with torch.no_grad():
        want = model(torch.as_tensor(obs), torch.as_tensor(tokens)).numpy()
    np.testing.assert_allclose(policy.logits(obs, tokens), want, atol=1e-4)


def _constant_policy(tmp_path, action: int):
    """A policy bundle whose logits always pick ``action``."""
    cfg = FiLMConfig(channels=4, hidden=8, dilations=(1,))
    model = FiLMPolicy(cfg)
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        model.logits.bias[action] = 10.0
    ckpt = tmp_path / "const.pt"
    _checkpoint(ckpt, model)
    export_policy(ckpt, tmp_path / f"const-{action}")
    return tmp_path / f"const-{action}"


@pytest.mark.parametrize("action", [DONE, 2])  # says done at once / walks forward for ever
def test_a_policy_that_always_fails_ends_the_episode_with_a_clear_outcome(tmp_path, action):
    executor = PolicyExecutor(_constant_policy(tmp_path, action), max_steps=16)
    env = make("key-door", min_plan_length=3, max_plan_length=3)
    t0 = time.perf_counter()
    episode = run_episode(env, 5, OracleSource(), executor=executor)
    assert time.perf_counter() - t0 < 30
    assert not episode.success and episode.failure == "policy failed"
    failed = [s for s in episode.trace if s.action and not s.feasible]
    assert failed and all(s.executable for s in failed)
    reason = failed[0].reason
    assert ("gave up" in reason) if action == DONE else ("ran out" in reason or "step" in reason)


def test_a_policy_gives_up_at_its_patience_taking_its_best_other_move_until_then(tmp_path):
    executor = PolicyExecutor(_constant_policy(tmp_path, DONE), max_steps=16, patience=3)
    env = make("key-door", min_plan_length=3, max_plan_length=3)
    env.reset(seed=5)
    result = executor(env, shortest_plan(env.unwrapped)[0])
    assert not result.success and "gave up" in result.reason
    assert len(result.actions) == 2 and DONE not in result.actions


def test_results_name_a_policy_as_it_was_given(tmp_path):
    bundle = _constant_policy(tmp_path, DONE)
    named = PolicyExecutor(bundle, patience=2, name="babyai/key-door")
    assert named.name == "policy babyai/key-door"
    assert PolicyExecutor(bundle).name == f"policy {bundle}"


def test_a_policy_caught_in_a_circle_takes_its_next_best_action(tmp_path):
    left = int(Actions.left)
    executor = PolicyExecutor(_constant_policy(tmp_path, left), max_steps=12)
    env = make("key-door", min_plan_length=3, max_plan_length=3)
    env.reset(seed=5)
    actions = executor(env, shortest_plan(env.unwrapped)[0]).actions
    assert actions[:4] == [left] * 4  # four turns bring the agent back to where it began
    assert actions[4] != left and len(actions) == 12


def test_the_oracle_controller_never_counts_as_a_policy_failure():
    env = make("two-corridors")
    for seed in range(3):
        episode = run_episode(env, seed, OracleSource())
        assert episode.success and episode.failure is None
        assert all(s.executable for s in episode.trace if s.action)


def test_skill_report_counts_each_plan_action(tiny_policy):
    _, bundle = tiny_policy
    report = skill_success(bundle, "key-door", tasks=2)
    trials = sum(r["trials"] for r in report["per_kind"].values())
    env = eval_setting("key-door").make_env()
    expected = 0
    for seed in (VALIDATION_SEED, VALIDATION_SEED + 1):
        env.reset(seed=seed)
        expected += len(shortest_plan(env.unwrapped))
    assert trials == expected
    for row in report["per_kind"].values():
        assert 0.0 <= row["rate"] <= 1.0 and row["ci"][0] <= row["rate"] <= row["ci"][1]


def test_bad_policy_input_is_refused_clearly(tiny_policy, grid_bundle, tmp_path):
    _, bundle = tiny_policy
    policy = load_policy(bundle)
    with pytest.raises(InputError, match="observations"):
        policy.logits(np.zeros((1, 7, 7, 3), np.float32), np.zeros((1, 4), np.int64))
    with pytest.raises(InputError, match="tokens"):
        policy.logits(np.zeros((1, 13, 13, 5), np.float32), np.zeros((1, 2), np.int64))
    with pytest.raises(InputError, match="NaN"):
        policy.logits(np.full((1, 13, 13, 5), np.nan, np.float32), np.zeros((1, 4), np.int64))
    with pytest.raises(BundleError, match="not a parl policy bundle"):
        load_policy(grid_bundle)
    with pytest.raises(BundleError, match="policy bundle"):
        load_policy(tmp_path)
    with pytest.raises(InputError, match="kind"):
        BCConfig.from_dict({"kind": "nonsense"})
    with pytest.raises(InputError, match="unknown \\[model\\] keys: grid"):
        BCConfig.from_dict({"model": {"grid": [7, 7]}})


def test_stop_labels_are_declared_simulator_queried(tiny_dataset, tmp_path):
    cfg = BCConfig(
        name="d",
        dataset=str(tiny_dataset),
        out_dir=str(tmp_path / "d"),
        epochs=1,
        stop_actions=2,
        stop_states=2,
        progress=False,
        max_trajectories=10,
        model=FiLMConfig(channels=8, hidden=16, dilations=(1, 2)),
    )
    manifest = json.loads(export_policy(train_policy(cfg), tmp_path / "b").read_text())
    assert manifest["supervision"] == ["a", "b"]
    for bad in ({"kind": "high-level", "stop_actions": 1}, {"stop_states": 0}):
        with pytest.raises(InputError, match="low-level|stop_states"):
            BCConfig.from_dict(bad)


def test_the_demo_runs_with_a_learned_policy(tmp_path):
    from parl.demo import run_demo

    lines: list[str] = []
    episode, gif = run_demo(
        "babyai/key-door",
        tmp_path / "demo.gif",
        policy=_constant_policy(tmp_path, DONE),
        echo=lines.append,
    )
    assert gif.is_file() and gif.stat().st_size > 0
    assert any("low level: the learned policy" in line for line in lines)
    assert not episode.success and episode.failure == "policy failed"
