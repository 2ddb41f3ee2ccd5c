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
from parl.training.config import ExportConfig, TrainConfig
from parl.training.data import load_trajectories, make_batch
from parl.training.export import export_checkpoint
from parl.training.losses import lr_factor
from parl.training.train import train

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


def tiny_config(dataset: Path, out: Path, model: dict | None = None, **changes) -> TrainConfig:
    """``training/tiny.toml`` on ``dataset``, writing to ``out``, with ``model`` changes to its
    architecture and ``changes`` to the rest."""
    cfg = TrainConfig.load(ROOT / "training" / "tiny.toml")
    arch = replace(cfg.model, **(model or {}))
    return replace(cfg, dataset=str(dataset), out_dir=str(out), model=arch, **changes)


def test_configs_load():
    """Every model recipe loads (as its architecture's config) and round-trips; the policy and
    baseline configs under ``policies/`` and ``baselines/`` and the kitchen's GC-BC and selector
    load with their own loaders."""
    from parl.baselines.a2c import A2CConfig
    from parl.baselines.gcbc import GCBCConfig
    from parl.policies.bc import BCConfig
    from parl.policies.selector import SelectorConfig
    from parl.training.config import load_recipe

    paths = sorted((ROOT / "training").rglob("*.toml"))
    special = ("policies", "baselines")
    models = [
        p for p in paths if p.parent.name not in special and p.stem not in ("gcbc", "selector")
    ]
    assert len(models) >= 6
    for path in models:
        cfg = load_recipe(path)
        assert cfg.dataset and cfg.name, path
        assert type(cfg).from_dict(cfg.to_json()) == cfg, path  # what checkpoints record
    assert GCBCConfig.load(ROOT / "training/kitchen/gcbc.toml").max_scenes == 280
    selector = SelectorConfig.load(ROOT / "training/kitchen/selector.toml")
    assert selector.mirror == 0.5 and selector.model.dim == 64
    assert SelectorConfig.from_dict(selector.to_json()) == selector  # what checkpoints record
    others = [p for p in paths if p.parent.name in special]
    assert len(others) >= 20
    for path in others:
        loader = A2CConfig if path.stem.endswith("-a2c") else BCConfig
        assert loader.load(path).name == path.stem, path
    recipe = TrainConfig.load(ROOT / "training/babyai/ablations/two-corridors-reach-targets.toml")
    assert recipe.model.content_transition and recipe.model.transition_dilations == (1, 1, 1, 1)
    assert recipe.export.snap_margin == 0.6 and recipe.reach_weight == 1.0


def test_a_config_names_its_unknown_or_misplaced_keys(tmp_path):
    """Top level, ``[model]`` and ``[export]`` each refuse keys they do not have, by name; an
    architecture key at the top level is pointed to ``[model]``; the schema's fields and a bad
    value are refused too."""
    with pytest.raises(InputError, match="unknown training config keys: chanels"):
        TrainConfig.from_dict({"chanels": 3})
    with pytest.raises(InputError, match="channels belong in \\[model\\]"):
        TrainConfig.from_dict({"channels": 3})
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\n[model]\nchannels = 8\nfeasibility_adittive = true\n')
    with pytest.raises(
        InputError, match="bad.toml: unknown \\[model\\] keys: feasibility_adittive"
    ):
        TrainConfig.load(path)
    with pytest.raises(InputError, match="vocab_size come from the dataset's schema"):
        TrainConfig.from_dict({"model": {"vocab_size": 13}})
    with pytest.raises(InputError, match="unknown \\[export\\] keys: snap"):
        TrainConfig.from_dict({"export": {"snap": True}})
    with pytest.raises(InputError, match="snap_margin must be in \\(0, 1\\)"):
        TrainConfig.from_dict({"export": {"snap_margin": 1.0}})
    with pytest.raises(InputError, match="content_transition needs content_channels"):
        TrainConfig.from_dict({"model": {"content_transition": True}})
    with pytest.raises(InputError, match="\\[model\\] must be a table"):
        TrainConfig.from_dict({"model": 3})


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


def test_resume_continues_identically(tiny_dataset, tmp_path):
    straight = load_checkpoint(train(tiny_config(tiny_dataset, tmp_path / "a")))
    cfg = tiny_config(tiny_dataset, tmp_path / "b")
    first = load_checkpoint(train(cfg, stop_after=1))
    assert first["epoch"] == 1
    resumed = load_checkpoint(train(cfg, resume=True))
    assert resumed["epoch"] == 2
    for k, v in straight["model"].items():
        assert torch.equal(v, resumed["model"][k]), k
    assert [h["val_loss"] for h in straight["history"]] == [
        h["val_loss"] for h in resumed["history"]
    ]


def test_resume_with_more_epochs_continues_a_finished_run(tiny_dataset, tmp_path):
    """A finished run resumed with a larger ``epochs`` trains on from its last epoch (on the
    schedule stretched to the new count), keeping the epochs it had."""
    cfg = tiny_config(tiny_dataset, tmp_path / "run", epochs=1)
    done = load_checkpoint(train(cfg))
    more = load_checkpoint(train(replace(cfg, epochs=2), resume=True))
    assert (done["epoch"], more["epoch"]) == (1, 2)
    assert more["history"][0] == done["history"][0] and len(more["history"]) == 2
    assert any(not torch.equal(v, more["model"][k]) for k, v in done["model"].items())


def test_export_and_cli(tiny_dataset, tmp_path):
    runner = CliRunner()
    from parl.cli import app

    config = ROOT / "training" / "tiny.toml"
    args = ["train", str(config), "--dataset", str(tiny_dataset), "--epochs", "2"]
    args += ["--out-dir", str(tmp_path / "run"), "--seed", "3"]
    res = runner.invoke(app, [*args, "--stop-after", "1"])
    assert res.exit_code == 0, res.output
    ckpt = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    assert ckpt["epoch"] == 1 and ckpt["config"]["epochs"] == 2  # stopped early, same schedule
    assert ckpt["config"]["seed"] == 3
    res = runner.invoke(
        app, ["export", str(tmp_path / "run" / "last.pt"), str(tmp_path / "bundle")]
    )
    assert res.exit_code == 0, res.output
    manifest = json.loads((tmp_path / "bundle" / "manifest.json").read_text())
    assert manifest["domain"] == "babyai"
    assert len(manifest["data"]["hash"]) == 64
    assert manifest["training"]["config"]["name"] == "tiny"
    assert manifest["supervision"]["levels"] == ["a", "b", "c"]  # tiny uses reach targets
    assert manifest["supervision"]["privileged"] is True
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
        train(replace(cfg, model=replace(cfg.model, channels=12), epochs=2), resume=True)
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
    model = dict(feasibility_keys=False, feasibility_conjunctive=True)
    model |= dict(feasibility_reach_gate=True, flood_from_reach=True, agent_start=True)
    cfg = tiny_config(tiny_dataset, tmp_path / "conjunctive", model, epochs=1)
    last = train(cfg)
    recorded = load_checkpoint(last)["model_config"]
    assert recorded["feasibility_conjunctive"] and recorded["feasibility_reach_gate"]
    bundle = export_checkpoint(last, tmp_path / "bundle")
    manifest = json.loads((bundle / "manifest.json").read_text())
    assert max(manifest["parity"]["max_abs_diff"].values()) < 1e-4
    with pytest.raises(InputError, match="content_transition"):  # no content channels to snap
        export_checkpoint(last, tmp_path / "snapped", snap_margin=0.5)


def test_withheld_combinations_are_never_labelled():
    from parl.envs.babyai import SCHEMA
    from parl.language import discover_schema
    from parl.training.data import allowed_actions

    schema = discover_schema([[a] for a in SCHEMA.actions])
    allowed = allowed_actions(schema, ["red key"])
    left_out = sorted(set(range(len(schema.actions))) - set(allowed.tolist()))
    assert [str(schema.actions[i]) for i in left_out] == ["(pick-up red key)"]


def test_a_content_channel_model_trains_and_exports_as_its_recipe_says(tiny_dataset, tmp_path):
    """The recipe's ``[export] snap_margin`` is recorded and used by ``parl export``; a call can
    override the margin or turn snapping off, and snapping without any margin is refused."""
    model = dict(content_channels=3, content_transition=True)
    model |= dict(flood_from_reach=True, agent_start=True)
    cfg = tiny_config(
        tiny_dataset, tmp_path / "content", model, epochs=1, export=ExportConfig(snap_margin=0.5)
    )
    last = train(cfg)
    ckpt = load_checkpoint(last)
    assert ckpt["model_config"]["content_channels"] == 3 and ckpt["model_config"]["agent_start"]
    assert ckpt["config"]["export"] == {"snap_margin": 0.5}
    runner = CliRunner()
    from parl.cli import app

    for flags, margin in (
        ([], 0.5),
        (["--snap-margin", "0.7"], 0.7),
        (["--no-snap-content"], None),
    ):
        out = tmp_path / f"bundle-{margin}"
        res = runner.invoke(app, ["export", str(last), str(out), *flags])
        assert res.exit_code == 0, res.output
        manifest = json.loads((out / "manifest.json").read_text())
        assert max(manifest["parity"]["max_abs_diff"].values()) < 1e-4
        assert manifest["training"]["snap_content"] is (margin is not None)
        assert manifest["training"]["snap_margin"] == margin
    with pytest.raises(InputError, match="turned off"):
        export_checkpoint(last, tmp_path / "x", snap=False, snap_margin=0.5)
    # the same checkpoint recorded without an [export] margin: --snap-content needs one
    unset = tmp_path / "unset.pt"
    save_checkpoint(unset, {**ckpt, "config": {**ckpt["config"], "export": {}}})
    res = runner.invoke(app, ["export", str(unset), str(tmp_path / "y"), "--snap-content"])
    assert res.exit_code == 2 and "needs a margin" in res.output, res.output
    unsnapped = json.loads((export_checkpoint(unset, tmp_path / "z") / "manifest.json").read_text())
    assert unsnapped["training"]["snap_margin"] is None


def test_a_checkpoint_recorded_with_retired_options(tiny_dataset, tmp_path):
    """An old checkpoint that recorded retired options as off still exports and resumes; one
    that used a retired model option is refused by name, and a run trained with a retired
    training option cannot be resumed."""
    from parl.models.grid import RETIRED_OPTIONS
    from parl.training.checkpoint import RETIRED_TRAINING_OPTIONS

    cfg = tiny_config(tiny_dataset, tmp_path / "run", epochs=1)
    last = train(cfg)
    ckpt = load_checkpoint(last)
    off = {**ckpt["model_config"], **RETIRED_OPTIONS}
    save_checkpoint(last, {**ckpt, "model_config": off})
    export_checkpoint(last, tmp_path / "bundle")
    for name in RETIRED_OPTIONS:
        used = tmp_path / f"{name}.pt"
        save_checkpoint(used, {**ckpt, "model_config": {**off, name: True}})
        with pytest.raises(CheckpointError, match=f"{name} = True: retired"):
            export_checkpoint(used, tmp_path / name)
    save_checkpoint(last, {**ckpt, "config": {**ckpt["config"], **RETIRED_TRAINING_OPTIONS}})
    assert load_checkpoint(train(replace(cfg, epochs=2), resume=True))["epoch"] == 2
    save_checkpoint(last, {**ckpt, "config": {**ckpt["config"], "rollout_noise": 0.1}})
    with pytest.raises(CheckpointError, match="rollout_noise = 0.1: retired"):
        train(replace(cfg, epochs=2), resume=True)
