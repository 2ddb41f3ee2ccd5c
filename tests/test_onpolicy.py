"""On-policy collection: a bundle's closed loop on training tasks, recorded as trajectories that
replay in the environment, capped at the task's plan length, resumable; and training on
demonstrations plus such data, fine-tuned from a checkpoint."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from parl.data.collect import CollectConfig, collect
from parl.data.dataset import Dataset
from parl.data.onpolicy import OnPolicyCollectConfig
from parl.envs.babyai import execute, make, split_options
from parl.errors import DatasetError, InputError
from parl.models.shipped import DEFAULT_MODEL, resolve_bundle
from parl.training.checkpoint import CheckpointError, load_checkpoint
from parl.training.config import TrainConfig
from parl.training.data import load_trajectories
from parl.training.train import train

ROOT = Path(__file__).resolve().parents[1]
BUNDLE = resolve_bundle(DEFAULT_MODEL)


def onpolicy_config(num: int = 12, **changes) -> OnPolicyCollectConfig:
    options = split_options("longer-steps", "train")
    return replace(
        OnPolicyCollectConfig(
            "key-door",
            num,
            str(BUNDLE),
            seed=500_000,
            shard_size=6,
            options=options,
            beam_width=4,
            accept_threshold=0.5,
        ),
        **changes,
    )


@pytest.fixture(scope="module")
def onpolicy_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("onpolicy") / "kd"
    collect(out, onpolicy_config(), workers=1, progress=False)
    return out


def test_trajectories_replay_and_respect_the_plan_length(onpolicy_dataset):
    env = make("key-door", **split_options("longer-steps", "train"))
    u = env.unwrapped
    with Dataset(onpolicy_dataset) as ds:
        trajectories = [ds[i] for i in range(len(ds))]
    assert len(trajectories) >= 12  # every episode gives at least one
    by_seed: dict[int, list] = {}
    for t in trajectories:
        by_seed.setdefault(t.seed, []).append(t)
        assert not any(not f for f in t.feasible[:-1])  # at most one failure, at the end
        assert t.failure == (not t.feasible[-1])
    for seed, parts in by_seed.items():
        env.reset(seed=seed)
        np.testing.assert_array_equal(parts[0].states[0], u.last_obs)
        successes = 0
        for t in parts:
            np.testing.assert_array_equal(t.states[0], u.last_obs)
            for i, (action, feasible) in enumerate(zip(t.actions, t.feasible, strict=True)):
                result = execute(env, action)
                assert result.success == feasible, (seed, action)
                np.testing.assert_array_equal(t.states[i + 1], u.last_obs)
                successes += feasible
        assert successes <= parts[0].plan_length


def test_collection_resumes_and_refuses_another_config(onpolicy_dataset, tmp_path):
    before = sorted(p.name for p in onpolicy_dataset.iterdir())
    collect(onpolicy_dataset, onpolicy_config(), workers=1, progress=False)  # nothing to do
    assert sorted(p.name for p in onpolicy_dataset.iterdir()) == before
    with pytest.raises(DatasetError, match="another config"):
        collect(onpolicy_dataset, onpolicy_config(beam_width=8), workers=1, progress=False)
    with pytest.raises(InputError, match="not a bundle"):
        onpolicy_config(bundle=str(tmp_path)).validated()


def test_training_on_extra_data_fine_tuned_from_a_checkpoint(onpolicy_dataset, tmp_path):
    demos = tmp_path / "demos"
    collect(demos, CollectConfig("key-door", 40, seed=0, shard_size=40), workers=1, progress=False)
    cfg = replace(
        TrainConfig.load(ROOT / "training" / "tiny.toml"),
        dataset=str(demos),
        out_dir=str(tmp_path / "base"),
        epochs=1,
    )
    base = load_checkpoint(train(cfg))
    both = replace(
        cfg,
        extra_datasets=[str(onpolicy_dataset)],
        init_checkpoint=str(tmp_path / "base" / "last.pt"),
        out_dir=str(tmp_path / "tuned"),
    )
    tuned = load_checkpoint(train(both))
    extra = len(load_trajectories(onpolicy_dataset))
    info = tuned["data"]
    assert info["trajectories"] == base["data"]["trajectories"] + extra
    assert info["extra_datasets"][0]["collection"]["kind"] == "on-policy"
    assert info["extra_datasets"][0]["collection"]["seed"] == 500_000
    # with no learning rate a fine-tuned run keeps the base weights, a fresh one its init
    frozen = load_checkpoint(train(replace(both, lr=0.0, out_dir=str(tmp_path / "frozen"))))
    fresh = load_checkpoint(
        train(replace(both, lr=0.0, init_checkpoint="", out_dir=str(tmp_path / "fresh")))
    )
    for key, value in base["model"].items():
        torch.testing.assert_close(frozen["model"][key], value, rtol=0, atol=0)
    assert not torch.equal(
        fresh["model"]["encoder.out.weight"], base["model"]["encoder.out.weight"]
    )
    other = replace(both, model=replace(both.model, channels=16), out_dir=str(tmp_path / "other"))
    with pytest.raises(CheckpointError, match="another architecture"):
        train(other)
    assert torch.isfinite(torch.as_tensor(tuned["history"][-1]["val_loss"]))


def test_cli_collects_and_refuses_test_tasks(tmp_path):
    from typer.testing import CliRunner

    from parl.cli import app

    runner = CliRunner()
    base = ["data", "collect-onpolicy", str(BUNDLE), "key-door", str(tmp_path / "op")]
    res = runner.invoke(app, [*base, "--split", "longer-steps/test", "-n", "2", "-w", "1"])
    assert res.exit_code == 2 and "training tasks" in res.output
    res = runner.invoke(
        app,
        [*base, "--split", "longer-steps/train", "-n", "2", "-w", "1", "--beam", "4", "--quiet"],
    )
    assert res.exit_code == 0, res.output
    with Dataset(tmp_path / "op") as ds:
        assert ds.config["kind"] == "on-policy" and ds.config["options"]["max_plan_length"] == 3
