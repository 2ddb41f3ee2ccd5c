"""Training the grid model on tiny datasets collected in the test: loss falls, fitting, resume,
export, CLI, bad input. DDP with 2 processes is in ``test_training_ddp.py``."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import parl
from parl.data.collect import CollectConfig, collect
from parl.errors import DatasetError, InputError
from parl.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from parl.training.config import TrainConfig
from parl.training.data import load_trajectories, make_batch
from parl.training.export import export_checkpoint
from parl.training.train import lr_factor, train

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("data") / "tiny"
    collect(
        out,
        CollectConfig("key-door", 120, seed=0, failure_prob=0.3, shard_size=60),
        workers=1,
        progress=False,
    )
    return out


def tiny_config(dataset: Path, out: Path, **changes) -> TrainConfig:
    cfg = TrainConfig.load(ROOT / "training" / "tiny.toml")
    return replace(cfg, dataset=str(dataset), out_dir=str(out), **changes)


def test_configs_load():
    for path in sorted((ROOT / "training").glob("*.toml")):
        cfg = TrainConfig.load(path)
        assert cfg.dataset and cfg.name, path
    with pytest.raises(InputError, match="unknown training config keys: chanels"):
        TrainConfig.from_dict({"chanels": 3})


def test_schedule_warms_up_then_decays():
    f = [lr_factor(s, 10, 100, 0.0) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[10:], f[11:], strict=False)) and f[-1] < 0.01


def test_data_is_retokenised_padded_and_labelled(tiny_dataset):
    data = load_trajectories(tiny_dataset)
    from parl.data.dataset import Dataset

    with Dataset(tiny_dataset) as ds:
        sample = next(ds.samples())
        first = [ds.schema.decode(r) for r in sample.actions]
    assert [data.schema.decode(r) for r in data.actions[: len(first)]] == first
    assert data.schema.vocabulary != ds.schema.vocabulary  # discovery orders words differently
    # the executed actions' labels agree with the dense labels of the state before them
    before = np.concatenate([data.s0[i] + np.arange(data.n[i]) for i in range(len(data))])
    assert (data.labels[before, data.action_index] == data.feasible).all()
    assert (~data.feasible).sum() > 10  # failure trajectories give negatives
    batch = make_batch(data, np.arange(8), np.random.default_rng(0), 6, 4)
    assert batch.states.shape[:2] == (8, batch.actions.shape[1] + 1)
    assert (batch.actions[~batch.step_mask] == 0).all()
    assert (batch.state_mask[:, 0]).all()
    assert not (batch.state_mask[:, 1:] & ~batch.step_mask).any()


def test_loss_falls(tiny_dataset, tmp_path):
    cfg = tiny_config(tiny_dataset, tmp_path / "fit", epochs=6, val_fraction=0.1, lr=1e-2)
    ckpt = load_checkpoint(train(cfg))
    h = ckpt["history"]
    assert len(h) == 6 and ckpt["epoch"] == 6
    assert h[-1]["val_loss"] < 0.7 * h[0]["val_loss"]
    assert h[-1]["val_latent"] < h[0]["val_latent"]
    assert h[-1]["val_reach"] < h[0]["val_reach"]
    assert (tmp_path / "fit" / "best.pt").exists()
    assert ckpt["schema"]["vocabulary"][0] == "<pad>"


@pytest.mark.parametrize("noise", [0.0, 0.1])
def test_resume_continues_identically(tiny_dataset, tmp_path, noise):
    """Also with ``rollout_noise``: its draws come from the batch's seeded generator."""
    straight = load_checkpoint(
        train(tiny_config(tiny_dataset, tmp_path / "a", rollout_noise=noise))
    )
    cfg = tiny_config(tiny_dataset, tmp_path / "b", rollout_noise=noise)
    first = load_checkpoint(train(cfg, stop_after=1))
    assert first["epoch"] == 1
    resumed = load_checkpoint(train(cfg, resume=True))
    assert resumed["epoch"] == 2
    for k, v in straight["model"].items():
        assert torch.equal(v, resumed["model"][k]), k
    assert [h["val_loss"] for h in straight["history"]] == [
        h["val_loss"] for h in resumed["history"]
    ]


def test_export_and_cli(tiny_dataset, tmp_path):
    runner = CliRunner()
    from parl.cli import app

    config = tmp_path / "tiny.toml"
    config.write_text(
        (ROOT / "training" / "tiny.toml").read_text() + f'\nout_dir = "{tmp_path / "run"}"\n'
    )
    args = ["train", str(config), "--dataset", str(tiny_dataset), "--epochs", "2"]
    res = runner.invoke(app, [*args, "--stop-after", "1"])
    assert res.exit_code == 0, res.output
    ckpt = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    assert ckpt["epoch"] == 1 and ckpt["config"]["epochs"] == 2  # stopped early, same schedule
    res = runner.invoke(
        app, ["export", str(tmp_path / "run" / "last.pt"), str(tmp_path / "bundle")]
    )
    assert res.exit_code == 0, res.output
    manifest = json.loads((tmp_path / "bundle" / "manifest.json").read_text())
    assert manifest["domain"] == "babyai"
    assert len(manifest["data"]["hash"]) == 64
    assert manifest["training"]["config"]["name"] == "tiny"
    assert max(manifest["parity"]["max_abs_diff"].values()) < 1e-4
    from parl.envs.babyai import goal_action, make

    env = make("key-door")
    obs, _ = env.reset(seed=12345)
    plan = parl.load(tmp_path / "bundle").plan(obs, goal_action(env.unwrapped))
    assert plan.stats is not None
    res = runner.invoke(app, ["export", str(tmp_path / "nothing.pt"), str(tmp_path / "b2")])
    assert res.exit_code == 2 and "no checkpoint" in res.output


def test_bad_input(tiny_dataset, tmp_path):
    cfg = tiny_config(tiny_dataset, tmp_path / "run", epochs=1)
    with pytest.raises(DatasetError, match="config expects"):
        train(replace(cfg, vocabulary=["<pad>", "pick-up", "red", "key"]))
    last = train(cfg)
    # resuming with another architecture names what it expected and what it found
    with pytest.raises(CheckpointError, match="expected .*channels.*found"):
        train(replace(cfg, channels=12, epochs=2), resume=True)
    ckpt = load_checkpoint(last)
    foreign = tmp_path / "foreign.pt"
    save_checkpoint(foreign, {**ckpt, "architecture": "object"})
    with pytest.raises(CheckpointError, match="'object'.*expected architecture 'grid'"):
        export_checkpoint(foreign, tmp_path / "x")
    reshaped = tmp_path / "reshaped.pt"
    state = dict(ckpt["model"])
    key = next(k for k in state if k.endswith("weight"))
    state[key] = torch.zeros(3, 3)
    save_checkpoint(reshaped, {**ckpt, "model": state})
    with pytest.raises(CheckpointError, match="another architecture.*expected .*found \\[3, 3\\]"):
        export_checkpoint(reshaped, tmp_path / "y")
    raw = tmp_path / "raw.pt"
    torch.save({"weights": 1}, raw)
    with pytest.raises(CheckpointError, match="not a parl checkpoint"):
        export_checkpoint(raw, tmp_path / "z")


def test_a_tiny_model_fits_feasibility(tiny_dataset):
    """Encoder + feasibility with the reachability channels fit a handful of states."""
    import torch.nn.functional as F

    from parl.models.grid import GridModel, GridModelConfig

    torch.manual_seed(0)
    data = load_trajectories(tiny_dataset, limit=12)
    cfg = GridModelConfig(
        vocab_size=len(data.schema.vocabulary),
        channels=16,
        encoder_dilations=(1, 2),
        feasibility_heads=4,
        feasibility_channels=8,
        flood_steps=30,
    )
    model = GridModel(cfg)
    opt = torch.optim.Adam(model.parameters(), 3e-3)
    obs = torch.as_tensor(data.states).float()
    table = torch.as_tensor(np.asarray(data.schema.token_table))
    labels = torch.as_tensor(data.labels).float().reshape(-1)
    reach = torch.as_tensor(data.reach).float()
    n = len(obs)
    for _ in range(120):
        z = model.encoder(obs)
        keys = model.feasibility.project(z).repeat_interleave(len(table), 0)
        logits = model.feasibility.head(keys, table.repeat(n, 1))
        loss = F.binary_cross_entropy_with_logits(logits, labels)
        loss = loss + F.binary_cross_entropy(z[..., -2:].clamp(1e-6, 1 - 1e-6), reach)
        opt.zero_grad()
        loss.backward()
        opt.step()
    pred = logits.detach() > 0
    y = labels.bool()
    f1 = 2 * (pred & y).sum() / (2 * (pred & y).sum() + (pred ^ y).sum())
    assert f1 > 0.9, float(f1)


def test_a_conjunctive_query_model_trains_and_exports(tiny_dataset, tmp_path):
    cfg = tiny_config(
        tiny_dataset,
        tmp_path / "conjunctive",
        epochs=1,
        feasibility_keys=False,
        feasibility_conjunctive=True,
        feasibility_reach_gate=True,
        flood_from_reach=True,
        agent_start=True,
    )
    last = train(cfg)
    recorded = load_checkpoint(last)["model_config"]
    assert recorded["feasibility_conjunctive"] and recorded["feasibility_reach_gate"]
    bundle = export_checkpoint(last, tmp_path / "bundle")
    manifest = json.loads((bundle / "manifest.json").read_text())
    assert max(manifest["parity"]["max_abs_diff"].values()) < 1e-4
    with pytest.raises(InputError, match="content_transition"):  # no content channels to snap
        export_checkpoint(last, tmp_path / "snapped", snap_content=True)


def test_rollout_noise_perturbs_only_the_rolled_content_and_still_fits(tiny_dataset, tmp_path):
    """``rollout_noise``: the noise lands on the content channels of the rolled latents, scaled
    by their RMS (context and flood untouched), changes what is learned, and the model still fits
    (validation, which rolls without noise, falls)."""
    from parl.models.grid import GridModel, GridModelConfig
    from parl.training.train import Rollout

    model = GridModel(GridModelConfig(channels=8, content_channels=3, content_transition=True))
    rollout = Rollout(model, 0.0, noise=0.5)
    z = torch.randn(2, 13, 13, 8)
    noise = torch.randn(2, 13, 13, 3)
    out = rollout.perturb(z, noise)
    torch.testing.assert_close(out[..., 3:], z[..., 3:], rtol=0, atol=0)
    rms = z[..., :3].pow(2).flatten(1).mean(1).sqrt()
    torch.testing.assert_close(out[..., :3] - z[..., :3], 0.5 * rms[:, None, None, None] * noise)
    changes = dict(epochs=3, val_fraction=0.1, lr=1e-2, content_channels=3)
    changes |= dict(content_transition=True, transition_dilations=[1, 1, 1, 1])
    runs = {}
    for noise_ in (0.0, 0.2):
        cfg = tiny_config(tiny_dataset, tmp_path / f"n{noise_}", rollout_noise=noise_, **changes)
        runs[noise_] = load_checkpoint(train(cfg))
    h = runs[0.2]["history"]
    assert h[-1]["val_loss"] < 0.8 * h[0]["val_loss"]
    assert h[-1]["val_loss"] != runs[0.0]["history"][-1]["val_loss"]
    with pytest.raises(InputError, match="rollout_noise"):
        train(tiny_config(tiny_dataset, tmp_path / "bad", rollout_noise=-1.0))


def test_withheld_combinations_are_never_labelled():
    from parl.envs.babyai import SCHEMA
    from parl.language import discover_schema
    from parl.training.data import allowed_actions

    schema = discover_schema([[a] for a in SCHEMA.actions])
    allowed = allowed_actions(schema, ["red key"])
    left_out = sorted(set(range(len(schema.actions))) - set(allowed.tolist()))
    assert [str(schema.actions[i]) for i in left_out] == ["(pick-up red key)"]


def test_a_content_channel_model_trains_and_exports(tiny_dataset, tmp_path):
    cfg = tiny_config(
        tiny_dataset,
        tmp_path / "content",
        epochs=1,
        content_channels=3,
        content_transition=True,
        transition_norm=True,
        feasibility_additive=True,
        context_norm=True,
        categorical_content=True,
        flood_from_reach=True,
        agent_start=True,
    )
    last = train(cfg)
    recorded = load_checkpoint(last)["model_config"]
    assert recorded["content_channels"] == 3 and recorded["transition_norm"]
    assert recorded["feasibility_additive"] and recorded["context_norm"]
    assert recorded["categorical_content"] and recorded["flood_from_reach"]
    assert recorded["agent_start"]
    for snap, margin in ((False, 1.0), (True, 1.0), (True, 0.5)):
        out = tmp_path / f"bundle-{snap}-{margin}"
        bundle = export_checkpoint(last, out, snap_content=snap, snap_margin=margin)
        manifest = json.loads((bundle / "manifest.json").read_text())
        assert max(manifest["parity"]["max_abs_diff"].values()) < 1e-4
        assert manifest["training"]["snap_content"] is snap
        assert manifest["training"]["snap_margin"] == (margin if snap else None)
