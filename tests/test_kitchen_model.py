"""The kitchen object model on small data: it learns, it exports to a bundle the Rust planner
plans with, it does not depend on the order of the slots, and bad kitchen input is refused."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

import parl
from parl.data.collect import collect
from parl.data.kitchen_demos import KitchenCollectConfig
from parl.errors import InputError
from parl.models.objects import ObjectModel, ObjectModelConfig
from parl.training.config import ObjectTrainConfig, load_recipe
from parl.training.data import allowed_actions
from parl.training.objects import (
    ObjectRollout,
    load_kitchen,
    load_object_checkpoint,
    make_batch,
    object_model_from_checkpoint,
    to_tensors,
    train,
    withheld,
)

TINY = {"dim": 32, "heads": 2, "encoder_points": 32, "point_widths": [16, 32]}
TINY |= {"encoder_layers": 1, "transition_layers": 1, "feasibility_layers": 1}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Six All-Objects scenes rendered at 64 x 48 (about 150 trajectories)."""
    out = tmp_path_factory.mktemp("kitchen") / "data"
    cfg = KitchenCollectConfig(
        "all-objects", 6, seed=3, shard_size=3, camera={"width": 64, "height": 48},
        options={"withhold": ["red bowl"]},
    )  # fmt: skip
    collect(out, cfg, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    """A tiny model trained on the six scenes (its own validation split is empty)."""
    run = tmp_path_factory.mktemp("run")
    cfg = ObjectTrainConfig.from_dict(
        {"name": "tiny", "dataset": str(dataset), "out_dir": str(run), "val_fraction": 0.0,
         "epochs": 120, "batch_size": 16, "lr": 3e-3, "warmup_epochs": 5, "dense_actions": 32,
         "focal_gamma": 0.0, "threads": 1, "progress": False, "model": TINY}
    )  # fmt: skip
    return cfg, train(cfg)


def top_k_recall(model, data, choices) -> float:
    """The share of each state's feasible actions among its k best-scored (k = how many are
    feasible), over the states of every trajectory: a ranking, blind to calibration."""
    batch = make_batch(data, np.arange(len(data)), None, 6, 0, choices, points=32)
    with torch.no_grad():
        out = ObjectRollout(model.eval(), 0.0)(to_tensors(batch))
    logits, labels = out["dense_logits"].numpy(), batch.dense_labels
    hits = total = 0
    for b, t in zip(*np.nonzero(batch.state_mask), strict=True):
        k = int(labels[b, t].sum())
        hits += int(labels[b, t][np.argsort(-logits[b, t])[:k]].sum())
        total += k
    return hits / total


def test_the_tiny_model_learns_the_tiny_domain(dataset, trained):
    """Training halves the loss and ranks the feasible actions of the training states well above
    where an untrained model ranks them (a random ranking puts about 1-3% of them on top)."""
    cfg, last = trained
    ckpt = load_object_checkpoint(last)
    model, schema = object_model_from_checkpoint(ckpt, str(last))
    data = load_kitchen(dataset, schema)
    choices = allowed_actions(schema, withheld(data.collection))
    torch.manual_seed(0)
    after = top_k_recall(model, data, choices)
    before = top_k_recall(ObjectModel(model.cfg), data, choices)
    assert after >= before + 0.1, (before, after)
    losses = [h["train_loss"] for h in ckpt["history"]]
    assert np.mean(losses[-5:]) < 0.6 * losses[0], losses
    assert ckpt["data"]["collection"]["options"]["withhold"] == ["red bowl"]


def test_training_resumes_where_it_stopped(dataset, tmp_path):
    """Two epochs, then two more with --resume, equal four in one go."""
    base = {"name": "r", "dataset": str(dataset), "val_fraction": 0.0, "epochs": 4,
            "batch_size": 32, "dense_actions": 8, "threads": 1, "progress": False,
            "model": TINY}  # fmt: skip
    one = ObjectTrainConfig.from_dict({**base, "out_dir": str(tmp_path / "one")})
    two = replace(one, out_dir=str(tmp_path / "two"))
    a = load_object_checkpoint(train(one))
    train(two, stop_after=2)
    b = load_object_checkpoint(train(two, resume=True))
    assert b["epoch"] == 4
    for k, v in a["model"].items():
        assert torch.allclose(v, b["model"][k], atol=1e-5), k


def test_export_matches_torch_and_the_rust_planner_plans(trained, tmp_path):
    """The bundle's four graphs agree with torch within 1e-4 (measured by the export), and the
    planner plans from a kitchen observation to a goal sentence."""
    from parl.training.export import export_checkpoint

    _, last = trained
    out = export_checkpoint(last, tmp_path / "bundle")
    planner = parl.load(out)
    manifest = planner.bundle.manifest
    assert manifest["domain"] == "kitchen" and manifest["format"] == "parl-bundle/2"
    assert max(manifest["parity"]["max_abs_diff"].values()) <= 1e-4
    assert manifest["supervision"]["label"] == "(a)+(b)"
    env = parl.envs.kitchen.make("all-objects", width=64, height=48)
    obs, info = env.reset(seed=5)
    env.close()
    plan = planner.plan(obs["points"], info["mission"], mask=obs["object_mask"].astype(bool))
    assert plan.stats["evaluations"] > 0
    if plan.found:
        assert str(plan.actions[-1]) == info["goal"]


def test_a_recipe_for_a_gpu_is_refused_clearly_without_one(dataset, tmp_path):
    """device = "cuda" where torch sees no GPU, and an unknown device, are InputErrors that say
    so (the paper-size recipe is such a recipe)."""
    base = {"name": "g", "dataset": str(dataset), "out_dir": str(tmp_path), "epochs": 1,
            "threads": 1, "progress": False, "model": TINY}  # fmt: skip
    with pytest.raises(InputError, match="device must be 'cpu' or 'cuda'"):
        ObjectTrainConfig.from_dict({**base, "device": "tpu"})
    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    with pytest.raises(InputError, match="torch sees no GPU"):
        train(ObjectTrainConfig.from_dict({**base, "device": "cuda"}))
    assert load_recipe("training/kitchen/paper-size-gpu.toml").device == "cuda"


def test_the_ranking_scores_a_state_against_its_labels():
    """Top-k recall, top-1 and AUC of one state: a perfect, a reversed and a tied ranking."""
    from parl.eval.ranking import state_scores

    labels = np.array([False, True, False, True, False])
    assert state_scores(np.array([0.1, 0.9, 0.2, 0.8, 0.0]), labels) == (1.0, 1.0, 1.0)
    assert state_scores(np.array([0.9, 0.1, 0.8, 0.2, 0.7]), labels) == (0.0, 0.0, 0.0)
    recall, top1, auc = state_scores(np.array([0.9, 0.8, 0.1, 0.1, 0.1]), labels)
    assert (recall, top1) == (0.5, 0.0) and 0.0 < auc < 1.0
    assert state_scores(np.zeros(5), np.zeros(5, bool)) is None


def test_the_trained_bundle_ranks_the_feasible_actions_first(trained, dataset, tmp_path):
    """`parl eval ranking` of the tiny model's bundle on its own scenes: the feasible actions rank
    well above chance along the demonstrations (chance: top-k recall about 0.01, AUC 0.5)."""
    from typer.testing import CliRunner

    from parl.cli import app
    from parl.training.export import export_checkpoint

    _, last = trained
    bundle = export_checkpoint(last, tmp_path / "bundle")
    res = CliRunner().invoke(
        app, ["eval", "ranking", str(bundle), str(dataset), "--limit", "20", "--no-progress",
              "--out", str(tmp_path / "out"), "--name", "tiny"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    table = json.loads((tmp_path / "out" / "ranking-tiny.json").read_text())
    first = table["offsets"][0]
    assert first["states"] > 20 and first["top_k_recall"] > 0.1 and first["auc"] > 0.7, first
    assert table["offsets"][1]["states"] > 0


def test_the_model_does_not_depend_on_the_slot_order():
    """Permuting the clouds permutes the object tokens and leaves every feasibility unchanged:
    no slot index (which would name the locations) reaches the model."""
    torch.manual_seed(0)
    cfg = ObjectModelConfig(vocab_size=20, **TINY)
    model = ObjectModel(cfg).eval()
    obs = torch.randn(3, 11, 512, 6)
    mask = torch.ones(3, 11, dtype=torch.bool)
    mask[:, 9:] = False
    perm = torch.randperm(11)
    table = torch.randint(1, 20, (40, 4))
    with torch.no_grad():
        z, zp = model.encoder(obs, mask), model.encoder(obs[:, perm], mask[:, perm])
        assert torch.allclose(z[:, perm], zp, atol=1e-5)
        f = model.feasibility.all_actions(z, mask, table)
        fp = model.feasibility.all_actions(zp, mask[:, perm], table)
        assert torch.allclose(f, fp, atol=1e-5)
        t = model.transition(z, mask, table[:3])
        tp = model.transition(zp, mask[:, perm], table[:3])
        assert torch.allclose(t[:, perm], tp, atol=1e-5)


def test_all_actions_equal_the_per_pair_scores():
    torch.manual_seed(1)
    model = ObjectModel(ObjectModelConfig(vocab_size=20, **TINY)).eval()
    z = model.encoder(torch.randn(2, 11, 512, 6), torch.ones(2, 11, dtype=torch.bool))
    mask = torch.ones(2, 11, dtype=torch.bool)
    table = torch.randint(1, 20, (30, 4))
    with torch.no_grad():
        every = model.feasibility.all_actions(z, mask, table)
        pairs = model.feasibility(
            z.repeat_interleave(30, 0), mask.repeat_interleave(30, 0), table.repeat(2, 1)
        ).reshape(2, 30)
    assert torch.allclose(every, pairs, atol=1e-6)


def test_bad_kitchen_input_is_refused(trained, tmp_path):
    """A cloud of the wrong shape, a mask hiding every object, and a BabyAI bundle given a
    kitchen state each raise a parl InputError naming the problem."""
    from parl.training.export import export_checkpoint

    planner = parl.load(export_checkpoint(trained[1], tmp_path / "bundle"))
    good = np.zeros((11, 512, 6), np.float32)
    mask = np.ones(11, bool)
    with pytest.raises(InputError, match="shape"):
        planner.plan(np.zeros((11, 256, 6), np.float32), "place the red mug in the sink", mask=mask)
    with pytest.raises(InputError, match="hides every object"):
        planner.plan(good, "place the red mug in the sink", mask=np.zeros(11, bool))
    with pytest.raises(InputError, match="object mask"):
        planner.plan(good, "place the red mug in the sink")
    babyai = parl.load("babyai/key-door")
    with pytest.raises(InputError, match="shape"):
        babyai.plan(good, "open the red door")


def test_recipes_name_their_architecture(tmp_path):
    """``parl train`` reads a kitchen recipe as the object model's; a wrong architecture or a
    grid key in its [model] table is refused by name."""
    cfg = load_recipe("training/kitchen/all-objects-and-sink.toml")
    assert isinstance(cfg, ObjectTrainConfig) and cfg.model.encoder_points == 128
    bad = tmp_path / "bad.toml"
    bad.write_text('architecture = "objects"\n[model]\nchannels = 8\n')
    with pytest.raises(InputError, match="unknown \\[model\\] keys: channels"):
        load_recipe(bad)
    bad.write_text('architecture = "voxels"\n')
    with pytest.raises(InputError, match="unknown architecture 'voxels'"):
        load_recipe(bad)


def test_the_shipped_kitchen_model_plans_a_sink_task_in_a_rendered_scene():
    """``parl.load("kitchen/sink")`` takes a rendered Sink test scene and the mission sentence
    and returns, with its stored settings, a plan of at most 4 actions that ends with the goal,
    quickly. (Whether the plan is right is what Table 2 measures: results/kitchen/.)"""
    import time

    from parl.eval.kitchen import VALIDATION_SEED, column

    planner = parl.load("kitchen/sink")
    assert planner.settings.horizon == 4 and planner.bundle.domain == "kitchen"
    env = column("sink-new-environment").make_env()
    try:
        obs, info = env.reset(seed=VALIDATION_SEED)
    finally:
        env.close()
    assert len(info["plan"]) == 2  # a two-step task: pick the object, place it in the sink
    start = time.perf_counter()
    plan = planner.plan(obs["points"], info["mission"], mask=obs["object_mask"])
    assert time.perf_counter() - start < 5.0
    assert plan.found and 1 <= len(plan.actions) <= 4
    assert str(plan.actions[-1]) == info["goal"]
    assert 0.0 < plan.score <= 1.0 and len(plan.scores) == len(plan.actions)
