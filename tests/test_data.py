"""Datasets: round trip, collection, resume after a killed run, bad files, the CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from parl.data import SCHEMA_VERSION, Dataset, write_shard
from parl.data.cli import app
from parl.data.collect import CollectConfig, collect
from parl.data.demos import MAX_DETOURS, collect_trajectory, detour_actions, feasible_actions
from parl.envs.babyai import OBS_SHAPE, SCHEMA, execute, make
from parl.errors import DatasetError, InputError

PYTHON_DIR = Path(__file__).resolve().parents[1] / "python"


def same(a, b) -> bool:
    return (
        a.index == b.index
        and a.seed == b.seed
        and a.instruction == b.instruction
        and a.goal == b.goal
        and a.actions == b.actions
        and a.feasible == b.feasible
        and a.success == b.success
        and a.failure == b.failure
        and np.array_equal(a.states, b.states)
        and np.array_equal(a.low_observations, b.low_observations)
        and np.array_equal(a.low_actions, b.low_actions)
        and np.array_equal(a.segments, b.segments)
    )


def test_trajectory_records_states_segments_and_labels():
    env = make("key-door")
    for seed in range(30):
        t = collect_trajectory(env, seed, failure_prob=0.5, index=seed)
        assert t.states.shape == (len(t.actions) + 1, *OBS_SHAPE) and t.states.dtype == np.uint8
        if t.failure:
            assert not t.success and t.feasible[:-1] == [True] * (len(t.actions) - 1)
            assert t.feasible[-1] is False
            assert len(t.actions) <= t.plan_length
        else:
            assert t.success and all(t.feasible) and len(t.actions) == t.plan_length
        for i in range(len(t.actions)):
            obs, acts = t.segment(i)
            assert len(obs) == len(acts)
            if len(obs):
                assert np.array_equal(obs[0], t.states[i])  # a segment starts at its state
        # replaying the low-level actions from the seed reproduces the final state
        env.reset(seed=seed)
        for a in t.low_actions:
            env.step(int(a))
        assert np.array_equal(env.last_obs, t.states[-1])


def test_detours_pick_up_distractors_and_still_reach_the_goal():
    env = make("all-objects")
    lengthened = 0
    for seed in range(30):
        plain = collect_trajectory(env, seed)
        t = collect_trajectory(env, seed, detour_prob=0.5)
        again = collect_trajectory(env, seed, detour_prob=0.5)
        assert t.actions == again.actions and np.array_equal(t.states, again.states)
        assert plain.success and t.success and all(t.feasible)
        extra = len(t.actions) - len(plain.actions)
        assert 0 <= extra <= 2 * MAX_DETOURS  # a detour may cost a re-pick-up besides itself
        if extra:
            lengthened += 1
            assert t.actions[-1] == plain.actions[-1] == t.goal  # it still ends at the goal
        # a successful step either follows a shortest plan or is a reachable distractor pick-up
        env.reset(seed=seed)
        for action in t.actions:
            assert action.verb == "open" or action in detour_actions(env) or action == t.goal
            execute(env, action)
    assert lengthened >= 10
    # without detours nothing changes: the demonstration is the shortest plan
    assert collect_trajectory(env, 3).actions == collect_trajectory(env, 3, detour_prob=0.0).actions


def test_feasible_actions_are_exactly_those_that_succeed_and_change_the_state():
    import copy

    env = make("all-objects")
    checked = 0
    for seed in range(6):
        env.reset(seed=seed)
        for step in [None, *collect_trajectory(env, seed).actions[:-1]]:
            if step is not None:
                execute(env, step)
            feasible = set(feasible_actions(env))
            u = env.unwrapped
            candidates = {a for a in map(_describe, u.grid.grid) if a is not None} | feasible
            for action in sorted(candidates, key=str):
                trial = copy.deepcopy(env)
                before = trial.unwrapped.last_obs.copy()
                result = execute(trial, action)
                changed = not np.array_equal(before, trial.unwrapped.last_obs)
                assert (action in feasible) == (result.success and changed), (seed, action)
                checked += 1
    assert checked > 100


def _describe(obj):
    from parl.envs.babyai.planner import describe

    return None if obj is None or obj.type == "wall" else describe(obj)


def test_exploration_trajectories_leave_the_plan_but_are_never_longer_than_it():
    env = make("all-objects", max_plan_length=3)
    explored = 0
    for seed in range(40):
        plain = collect_trajectory(env, seed)
        t = collect_trajectory(env, seed, explore_prob=0.5)
        again = collect_trajectory(env, seed, explore_prob=0.5)
        assert t.actions == again.actions and np.array_equal(t.states, again.states)
        assert all(t.feasible) and len(t.actions) <= t.plan_length
        if t.actions != plain.actions:
            explored += 1
            k = next(
                i for i, (a, b) in enumerate(zip(t.actions, plain.actions, strict=False)) if a != b
            )
            assert t.actions[:k] == plain.actions[:k]  # a plan prefix, then off the plan
        env.reset(seed=seed)
        for action in t.actions:  # every action was feasible when it was taken
            assert action in feasible_actions(env)
            execute(env, action)
    assert explored >= 10
    # without exploration nothing changes
    plain = collect_trajectory(env, 3)
    assert plain.actions == collect_trajectory(env, 3, explore_prob=0.0).actions


def test_round_trip(tmp_path):
    env = make("all-objects")
    trajs = [collect_trajectory(env, s, failure_prob=0.3, index=s) for s in range(12)]
    path = write_shard(tmp_path / "one.h5", trajs, {"config": {"options": {"setting": "x"}}})
    with Dataset(path) as ds:
        assert len(ds) == 12
        for a, b in zip(trajs, ds, strict=True):
            assert same(a, b)
        samples = list(ds.samples())
        assert [s.instruction for s in samples] == [t.instruction for t in trajs]
        s = samples[3]
        assert s.states.dtype == np.float32 and s.states.shape[1:] == OBS_SHAPE
        assert s.actions.shape == (len(trajs[3].actions), 4)
        assert [SCHEMA.decode(r) for r in s.actions] == trajs[3].actions
        assert s.feasible.tolist() == trajs[3].feasible
        info = ds.info()
        assert info["trajectories"] == 12
        assert sum(info["plan_length_histogram"].values()) == 12
        assert info["feasible"] + info["infeasible"] == sum(len(t.actions) for t in trajs)
        assert info["infeasible"] == sum(not x for t in trajs for x in t.feasible)


def test_collect_is_deterministic_and_sharded(tmp_path):
    cfg = CollectConfig("two-corridors", 45, seed=100, failure_prob=0.3, shard_size=20)
    collect(tmp_path / "d", cfg, workers=1, progress=False)
    env = make("two-corridors")
    with Dataset(tmp_path / "d") as ds:
        assert ds.info()["shards"] == 3 and len(ds) == 45
        assert ds.column("index").tolist() == list(range(45))
        assert same(ds[44], collect_trajectory(env, 144, 0.3, index=44))


def test_resume_after_killed_run_has_no_duplicate_and_no_gap(tmp_path):
    out = tmp_path / "kd"
    cmd = [
        sys.executable, "-m", "parl.data.cli", "collect", "key-door", str(out),
        "-n", "1500", "--shard-size", "25", "-w", "2", "--seed", "7", "--quiet",
    ]  # fmt: skip
    env = {
        **os.environ,
        "PYTHONPATH": f"{PYTHON_DIR}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
    }
    proc = subprocess.Popen(cmd, env=env, start_new_session=True)
    deadline = time.time() + 120
    while len(list(out.glob("shard-*.h5"))) < 3:
        assert proc.poll() is None, "collection ended before it could be killed"
        assert time.time() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(out.glob("shard-*.h5")))
    assert 3 <= done < 60, "the run must be killed part-way"
    with pytest.raises(DatasetError, match="incomplete"):
        Dataset(out)
    subprocess.run(cmd, env=env, check=True, timeout=300)
    assert not list(out.glob(".*.tmp"))
    with Dataset(out) as ds:
        index = ds.column("index")
        assert sorted(index.tolist()) == list(range(1500)) and len(index) == 1500
        assert (ds.column("seed") == index + 7).all()
        kd = make("key-door")
        for i in (0, 777, 1499):
            assert same(ds[i], collect_trajectory(kd, 7 + i, 0.2, index=i))


def test_resume_refuses_another_config(tmp_path):
    collect(tmp_path / "d", CollectConfig("key-door", 5, shard_size=5), 1, progress=False)
    with pytest.raises(DatasetError, match="another config"):
        collect(tmp_path / "d", CollectConfig("key-door", 5, seed=1, shard_size=5), 1, False)


def test_bad_files_are_clear_errors(tmp_path):
    env = make("key-door")
    path = write_shard(tmp_path / "s.h5", [collect_trajectory(env, 0)])
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    with pytest.raises(DatasetError, match="schema version"):
        Dataset(path)
    good = write_shard(tmp_path / "g.h5", [collect_trajectory(env, s) for s in range(20)])
    data = good.read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated or foreign"):
        Dataset(tmp_path / "cut.h5")
    with h5py.File(tmp_path / "foreign.h5", "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(DatasetError, match="not a parl dataset"):
        Dataset(tmp_path / "foreign.h5")
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(DatasetError):
        Dataset(tmp_path / "text.h5")
    with pytest.raises(DatasetError, match="does not exist"):
        Dataset(tmp_path / "nope")
    d = tmp_path / "dir"
    collect(d, CollectConfig("key-door", 4, shard_size=2), 1, progress=False)
    meta = json.loads((d / "meta.json").read_text())
    (d / "meta.json").write_text(json.dumps({**meta, "schema_version": 0}))
    with pytest.raises(DatasetError, match="schema version 0"):
        Dataset(d)
    with pytest.raises(DatasetError):
        Dataset(tmp_path)  # a directory without meta.json


def test_collect_config_errors():
    with pytest.raises(InputError, match="unknown BabyAI setting"):
        collect("unused", CollectConfig("kitchen", 5))
    with pytest.raises(InputError, match="above max_plan_length"):
        collect(
            "unused",
            CollectConfig("key-door", 5, options={"min_plan_length": 7, "max_plan_length": 1}),
        )
    with pytest.raises(InputError, match="failure_prob"):
        collect("unused", CollectConfig("key-door", 5, failure_prob=2))


def test_cli_collect_and_info(tmp_path):
    runner = CliRunner()
    out = tmp_path / "c"
    res = runner.invoke(
        app,
        ["collect", "all-objects", str(out), "-n", "30", "-w", "1", "--quiet",
         "--split", "longer-steps/train"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "collecting the BabyAI all-objects setting" in res.output  # not the kitchen's
    res = runner.invoke(app, ["info", str(out)])
    assert res.exit_code == 0 and "trajectories: 30" in res.output
    assert "plan length histogram" in res.output and "feasible/infeasible" in res.output
    data = json.loads(runner.invoke(app, ["info", str(out), "--json"]).output)
    assert set(data["plan_length_histogram"]) <= {"1", "3"}  # the split's max of 3 actions
    res = runner.invoke(app, ["collect", "key-dor", str(tmp_path / "x"), "-n", "3"])
    assert res.exit_code == 2 and "unknown BabyAI setting 'key-dor'" in res.output
    res = runner.invoke(app, ["collect", "sink", str(tmp_path / "x"), "-n", "3"])
    assert res.exit_code == 2 and "parl data collect-kitchen sink" in res.output
    assert not (tmp_path / "x").exists()
    res = runner.invoke(app, ["info", str(tmp_path / "nope")])
    assert res.exit_code == 2 and "does not exist" in res.output
