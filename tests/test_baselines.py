"""The BabyAI baselines of Table 1: samples, envs, BC, A2C and evaluation, on a tiny dataset."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from minigrid.minigrid_env import MiniGridEnv

from parl.baselines.a2c import A2CConfig, build, load_model
from parl.baselines.a2c import train as train_a2c
from parl.baselines.envs import (
    EndToEndEnv,
    HighLevelEnv,
    evaluation_env,
    scaled_reward,
    training_env,
)
from parl.baselines.evaluate import BASELINES, evaluate, run_episodes, write_results, write_table
from parl.baselines.samples import (
    MISSION_WORDS,
    Demonstration,
    demonstrations,
    end_to_end_samples,
    high_level_samples,
    mission_tokens,
    replay_env,
    replay_views,
)
from parl.data.collect import CollectConfig, collect
from parl.data.dataset import Dataset
from parl.envs.babyai import SCHEMA, make, shortest_plan, split_options
from parl.errors import DatasetError, InputError
from parl.eval.tasks import TEST_SEED
from parl.policies.bc import BCConfig, policy_from_checkpoint
from parl.policies.bc import train as train_bc
from parl.policies.export import export_policy

torch.set_num_threads(1)

SMALL = {"channels": 16, "dilations": [1, 2], "word_dim": 8, "reduced": 4, "hidden": 64}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """40 key-door trajectories of the longer-steps training split, in two shards, with failure
    and exploration trajectories among them (which the baselines must not clone)."""
    out = tmp_path_factory.mktemp("data") / "tiny"
    options = split_options("longer-steps", "train")
    config = CollectConfig(
        "key-door", 40, failure_prob=0.2, shard_size=20, options=options, explore_prob=0.3
    )
    collect(out, config, workers=1, progress=False)
    return out


def _trajectories(path: Path) -> tuple[list, list]:
    with Dataset(path) as ds:
        trajs = list(ds)
    kept = [t for t in trajs if t.success and not t.failure]
    return trajs, kept


def test_mission_tokens_and_bad_words():
    ids = {w: i for i, w in enumerate(MISSION_WORDS)}
    got = mission_tokens("Pick up the red key")
    assert got.dtype == np.int64 and got.shape == (8,)
    want = [ids[w] for w in ("pick", "up", "the", "red", "key")]
    assert got.tolist() == [*want, 0, 0, 0]
    assert MISSION_WORDS[0] == "<pad>" and 0 not in got[:5]
    with pytest.raises(InputError, match="'pink'"):
        mission_tokens("pick up the pink key")
    with pytest.raises(InputError, match="at most 8"):
        mission_tokens("pick up the red key and then the blue key")
    with pytest.raises(InputError, match="must be a string"):
        mission_tokens(None)  # type: ignore[arg-type]


def test_end_to_end_samples_are_the_demonstrations_egocentric_views(tiny):
    trajs, kept = _trajectories(tiny)
    assert 0 < len(kept) < len(trajs)  # the tiny dataset has trajectories to skip
    s = end_to_end_samples(tiny)
    assert s.observations.shape == (sum(t.num_steps for t in kept), 7, 7, 3)
    assert s.observations.dtype == np.uint8 and s.num_actions == 7
    assert s.targets.tolist() == np.concatenate([t.low_actions for t in kept]).tolist()
    assert set(np.unique(s.trajectory)) == {t.index for t in kept if t.num_steps}
    assert s.info["demonstrations"] == len(kept) and s.vocabulary == list(MISSION_WORDS)
    # every view against minigrid's own egocentric image of a fresh replay
    env = make("key-door", **split_options("longer-steps", "train"))
    rows = iter(range(len(s)))
    for t in kept:
        env.reset(seed=t.seed)
        for a in t.low_actions:
            r = next(rows)
            assert np.array_equal(s.observations[r], MiniGridEnv.gen_obs(env)["image"])
            assert s.tokens[r].tolist() == mission_tokens(t.instruction).tolist()
            env.step(int(a))
        assert env.carrying is env.task.target  # the replay reaches the goal, as recorded


def test_a_replay_that_leaves_the_recording_is_an_error(tiny):
    with Dataset(tiny) as ds:
        demo = next(d for d in demonstrations(ds) if len(d.low_actions) >= 2)
        env = replay_env(ds)
    first = int(demo.low_actions[0])
    bad = demo.low_actions.copy()
    bad[0] = 0 if first != 0 else 1  # turn instead: the next recorded view cannot match
    tampered = Demonstration(**{**demo.__dict__, "low_actions": bad})
    assert replay_views(env, demo).shape == (len(bad), 7, 7, 3)
    with pytest.raises(DatasetError, match="diverges .* step 1"):
        replay_views(env, tampered)


def test_high_level_samples_label_each_state_with_its_action_index(tiny):
    _, kept = _trajectories(tiny)
    s = high_level_samples(tiny)
    assert s.observations.shape == (sum(len(t.actions) for t in kept), 13, 13, 5)
    assert s.num_actions == 24 and s.kinds == ["open", "pick-up"]
    want = [SCHEMA.action_index[a] for t in kept for a in t.actions]
    assert s.targets.tolist() == want
    states = np.concatenate([t.states[:-1] for t in kept])
    assert np.array_equal(s.observations, states)
    assert s.kind.tolist() == [int(SCHEMA.actions[i].verb == "pick-up") for i in want]


@pytest.mark.parametrize("kind, epochs, batch", [("high-level", 60, 16), ("end-to-end", 25, 32)])
def test_bc_fits_a_tiny_dataset_and_exports(tiny, tmp_path, kind, epochs, batch):
    cfg = BCConfig.from_dict(
        {
            "name": f"tiny-{kind}",
            "kind": kind,
            "dataset": str(tiny),
            "out_dir": str(tmp_path / kind),
            "epochs": epochs,
            "batch_size": batch,
            "lr": 3e-3,
            "warmup_epochs": 0.0,
            "val_fraction": 0.05,
            "progress": False,
            "model": SMALL,
        }
    )
    last = train_bc(cfg)
    ckpt = torch.load(last, weights_only=False)
    history = ckpt["history"]
    assert history[-1]["train_loss"] < 0.5 * history[0]["train_loss"]
    samples = (high_level_samples if kind == "high-level" else end_to_end_samples)(tiny)
    model = policy_from_checkpoint(ckpt)
    with torch.no_grad():
        pred = model(torch.as_tensor(samples.observations), torch.as_tensor(samples.tokens))
    accuracy = float((pred.argmax(1).numpy() == samples.targets).mean())
    assert accuracy > 0.9, accuracy  # the training samples, val's few included
    bundle = tmp_path / kind / "policy"
    export_policy(last, bundle)
    result = evaluate(f"{kind}-bc", bundle, "key-door", num_tasks=2, envs=2, progress=False)
    assert [e.seed for e in result.episodes] == [TEST_SEED, TEST_SEED + 1]


def _oracle(env: HighLevelEnv):
    def act(obs):
        plan = shortest_plan(env.u)
        return np.array([SCHEMA.action_index[plan[0]]]), np.ones(1)

    return act


def test_high_level_env_reward_and_termination():
    env = training_env("high-level", "key-door")
    obs, info = env.reset(seed=5)
    assert set(obs) == {"grid", "mission"} and obs["grid"].shape == (13, 13, 5)
    assert 0 <= info["task_seed"] < TEST_SEED
    plan = shortest_plan(env.u)
    for i, action in enumerate(plan):
        obs, reward, terminated, truncated, info = env.step(SCHEMA.action_index[action])
        assert not truncated and info["feasible"]
        if i < len(plan) - 1:
            assert (reward, terminated) == (0.0, False)
    steps = env.u.step_count
    assert terminated and info["success"] and 0 < steps < 200
    assert reward == pytest.approx(1 - 0.9 * steps / 200) == pytest.approx(scaled_reward(steps))
    # a task whose target is not yet held: repeating a do-nothing action ends at 40 actions
    env.reset(options={"task_seed": TEST_SEED})
    absent = next(i for i, a in enumerate(SCHEMA.actions) if shortest_plan(env.u, a) is None)
    for k in range(40):
        obs, reward, terminated, truncated, info = env.step(absent)
        assert reward == 0.0 and not terminated and not info["feasible"]
        assert truncated == (k == 39)
    assert env.u.step_count == 0


def test_end_to_end_env_reward_and_step_limit(tiny):
    env = training_env("end-to-end", "key-door")
    assert isinstance(env, EndToEndEnv) and env.action_space.n == 7
    _, kept = _trajectories(tiny)
    demo = kept[-1]
    obs, info = env.reset(options={"task_seed": demo.seed})
    assert info["mission"] == demo.instruction and obs["image"].shape == (7, 7, 3)
    for k, a in enumerate(demo.low_actions):
        obs, reward, terminated, truncated, info = env.step(int(a))
        assert terminated == (k == demo.num_steps - 1) and not truncated
    assert reward == pytest.approx(1 - 0.9 * demo.num_steps / 200)
    env.reset(options={"task_seed": demo.seed})
    for k in range(200):  # turning in place never ends the mission: truncated at step 200
        _, reward, terminated, truncated, _ = env.step(0)
        assert reward == 0.0 and not terminated and truncated == (k == 199)


def test_training_tasks_are_a_seeded_stream_below_the_test_seeds():
    env = training_env("high-level", "all-objects-red-key")
    assert env.u.options.withhold == (("red", "key"),)  # the novel-combination training split

    def draw(seed: int) -> list[int]:
        first = env.reset(seed=seed)[1]["task_seed"]
        return [first] + [env.reset()[1]["task_seed"] for _ in range(4)]

    assert draw(3) == draw(3) != draw(4)
    assert all(0 <= s < TEST_SEED for s in draw(3))
    assert evaluation_env("high-level", "key-door").u.options.min_plan_length == 5


def test_evaluation_tells_success_from_failure():
    env = evaluation_env("high-level", "key-door")
    won = run_episodes([env], [TEST_SEED, TEST_SEED + 1], _oracle(env))
    assert [e.success for e in won] == [True, True] and all(e.end == "success" for e in won)
    assert [len(e.trace) for e in won] == [e.plan_length for e in won]
    lost = run_episodes([env], [TEST_SEED], lambda obs: (np.zeros(1, int), np.ones(1)))
    assert not lost[0].success and lost[0].end == "action limit" and len(lost[0].trace) == 40
    ego = evaluation_env("end-to-end", "key-door")
    spun = run_episodes([ego], [TEST_SEED], lambda obs: (np.zeros(1, int), np.ones(1)))
    assert spun[0].end == "step limit" and spun[0].steps == 200 and spun[0].trace == []


@pytest.mark.parametrize("kind", ["high-level", "end-to-end"])
def test_a2c_trains_reproducibly_and_evaluates(tmp_path, kind):
    cfg = A2CConfig(
        name=f"tiny-{kind}",
        kind=kind,
        setting="key-door",
        out_dir=str(tmp_path / "a"),
        total_frames=256,
        n_envs=4,
        n_steps=8,
        log_every=128,
        progress=False,
        model=SMALL,
    )
    path = train_a2c(cfg)
    again = train_a2c(replace(cfg, out_dir=str(tmp_path / "b")))
    first, second = load_model(path).policy.state_dict(), load_model(again).policy.state_dict()
    assert all(torch.equal(first[k], second[k]) for k in first)
    init = build(cfg).policy.state_dict()  # the same seed's weights before training
    assert not all(torch.equal(first[k], init[k]) for k in first)  # 256 frames trained them
    name = f"{kind}-a2c"
    result = evaluate(name, path, "key-door", num_tasks=2, envs=2, progress=False)
    twice = evaluate(name, path, "key-door", num_tasks=2, envs=1, progress=False)

    def outcome(episodes):
        return [(e.seed, e.success, e.steps, e.end, [s.action for s in e.trace]) for e in episodes]

    assert outcome(result.episodes) == outcome(twice.episodes)  # batched or not, the same
    for e in result.episodes:
        assert e.success == (e.end == "success")
        assert e.steps <= 200 and (e.success or e.steps == 200 or len(e.trace) == 40)
    out = tmp_path / "results" / name
    write_results(result, out)
    summary = (out / "summary.json").read_text()
    assert '"tasks": 2' in summary and (out / "results.md").exists()
    assert f"| {BASELINES[name].title} |" in write_table(out.parent).read_text()
    assert json.loads(summary)["settings"]["key-door"]["training"] is None
    shutil.copyfile(path.parent / "train.json", out / "train-key-door.json")
    write_results(result, out)  # the run's budget is now reported beside its results
    training = json.loads((out / "summary.json").read_text())["settings"]["key-door"]["training"]
    assert training["frames"] == 256 and training["seconds"] > 0
    assert "256 frames" in (out / "results.md").read_text()


def test_configs_load_and_bad_input_is_named(tmp_path):
    root = Path(__file__).resolve().parents[1] / "training" / "babyai" / "baselines"
    bc = sorted(root.glob("*-bc.toml"))
    a2c = sorted(root.glob("*-a2c.toml"))
    assert len(bc) == 8 and len(a2c) == 8
    assert {BCConfig.load(p).kind for p in bc} == {"end-to-end", "high-level"}
    assert {A2CConfig.load(p).setting for p in a2c} == {
        "key-door",
        "all-objects",
        "two-corridors",
        "all-objects-red-key",
    }
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "high-level"\nframes = 3\n')
    with pytest.raises(InputError, match="frames"):
        A2CConfig.load(bad)
    with pytest.raises(InputError, match="unknown baseline kind"):
        A2CConfig(kind="mid-level")
    with pytest.raises(InputError, match="unknown evaluation setting"):
        A2CConfig(setting="kitchen")
