"""The kitchen's learned selector on small data: its targets are read off the clouds correctly,
a tiny selector fits a tiny dataset, its export matches torch, and the env executes its slots."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from parl.data.collect import collect
from parl.data.kitchen_demos import KitchenCollectConfig
from parl.errors import BundleError, InputError
from parl.policies.selector import (
    NUM_LOCATIONS,
    SelectorConfig,
    accuracy,
    load_selector_checkpoint,
    location_agreement,
    selection_samples,
    selector_from_checkpoint,
    train_selector,
)
from parl.policies.selector_bundle import export_selector, load_selector
from parl.training.objects import load_kitchen

TINY = {"dim": 32, "heads": 2, "encoder_points": 32, "point_widths": [16, 32]}
TINY |= {"encoder_layers": 1, "transition_layers": 0, "feasibility_layers": 1}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Six Sink scenes rendered at 64 x 48."""
    out = tmp_path_factory.mktemp("kitchen-selector") / "data"
    cfg = KitchenCollectConfig("sink", 6, seed=5, shard_size=3, camera={"width": 64, "height": 48})
    collect(out, cfg, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory):
    run = tmp_path_factory.mktemp("selector-run")
    cfg = SelectorConfig.from_dict(
        {"name": "tiny", "dataset": str(dataset), "out_dir": str(run), "val_fraction": 0.0,
         "epochs": 60, "batch_size": 32, "lr": 3e-3, "warmup_epochs": 2, "threads": 1,
         "progress": False, "model": TINY}
    )  # fmt: skip
    return cfg, train_selector(cfg)


def test_targets_are_the_moved_object_and_the_named_location(dataset):
    data = load_kitchen(dataset)
    samples = selection_samples(data)
    pick = data.actions[samples.action, 0] == data.schema.vocabulary.index("pick")
    assert pick.any() and (~pick).any()
    assert (samples.target[pick] >= NUM_LOCATIONS).all()  # picks act on an object slot
    assert (samples.target[~pick] < NUM_LOCATIONS).all()  # places on a location slot
    assert data.masks[samples.state, samples.target].all()  # a slot the state shows
    assert location_agreement(data, samples) >= 0.95


def test_the_mirror_swaps_left_and_right_only(dataset):
    """The reflection the selector trains on: x negated, the two counters' words swapped in
    the actions, every other word and action unchanged."""
    from parl.training.mirror import LEFT, RIGHT, Mirror

    data = load_kitchen(dataset)
    m = Mirror.of(data.schema)
    assert (m.actions[m.actions] == np.arange(len(m.actions))).all()  # an involution
    assert (m.tokens[m.tokens] == np.arange(len(m.tokens))).all()
    for a, b in enumerate(m.actions):
        assert (a != b) == bool(set(data.schema.actions[a].args[1]) & {LEFT, RIGHT})
    vocab = list(data.schema.vocabulary)
    assert m.tokens[vocab.index(LEFT)] == vocab.index(RIGHT)
    clouds = data.states[:4].astype(np.float32)
    flipped = Mirror.clouds(clouds)
    assert np.array_equal(flipped[..., 0], -clouds[..., 0])
    assert np.array_equal(flipped[..., 1:], clouds[..., 1:])


def test_a_tiny_selector_fits_the_tiny_dataset(dataset, trained):
    cfg, last = trained
    data = load_kitchen(dataset)
    samples = selection_samples(data)
    model = selector_from_checkpoint(load_selector_checkpoint(last))
    fitted = accuracy(model, data, samples, np.arange(len(samples.state)))
    # chance: one of the 2-4 objects for a pick, one of 5 locations for a place
    assert fitted > 0.9
    fresh = type(model)(model.cfg).eval()
    assert accuracy(fresh, data, samples, np.arange(len(samples.state))) < 0.6
    history = load_selector_checkpoint(last)["history"]
    assert history[-1]["train_loss"] < history[0]["train_loss"]


def test_export_matches_torch_and_the_env_executes_the_selected_slot(trained, tmp_path):
    from parl.envs.kitchen import SCHEMA, make

    _, last = trained
    manifest = export_selector(last, tmp_path / "selector")
    selector = load_selector(tmp_path / "selector")
    assert selector.manifest["parity_max_abs"] <= 1e-4
    assert selector.manifest["supervision"] == ["a"]
    assert manifest.parent == selector.path
    model = selector_from_checkpoint(load_selector_checkpoint(last))
    env = make("sink", width=64, height=48)
    try:
        obs, info = env.reset(seed=11)
        first = env.plan[0]
        logits = selector.logits(obs["points"], obs["object_mask"], first)
        with torch.no_grad():
            want = model(
                torch.as_tensor(obs["points"][None]),
                torch.as_tensor(obs["object_mask"][None].astype(bool)),
                torch.as_tensor([selector.schema.tokens(first)]),
            )[0].numpy()
        shown = obs["object_mask"].astype(bool)
        assert np.abs(logits - want)[shown].max() < 1e-4
        assert first.verb == "pick"  # a pick chooses among the object slots only
        assert selector.select(obs["points"], obs["object_mask"], first) >= NUM_LOCATIONS
        with pytest.raises(InputError, match="shape"):
            selector.select(obs["points"][:5], obs["object_mask"], first)
        # the oracle's slot for the plan's first pick: the object it names
        i = env.world.resolve(first)[0]
        snap = env.world.snapshot()
        _, _, _, _, wrong = env.step_selected(SCHEMA.action_index[first], 0)  # a location slot
        assert not wrong["feasible"] and "slot 0" in wrong["reason"]
        env.world.restore(snap)
        _, _, _, _, right = env.step_selected(SCHEMA.action_index[first], NUM_LOCATIONS + i)
        assert right["feasible"] and right["executed"] == str(first)
        with pytest.raises(InputError, match="slot"):
            env.step_selected(0, 11)
        # the closed loop executes through the selector: the oracle's slots succeed, slot 0 never
        from parl.envs.kitchen.layout import LOCATIONS
        from parl.eval.kitchen import oracle_proposer, run_episode

        def oracle_slot(obs, action):
            i, loc = env.world.resolve(action)
            return NUM_LOCATIONS + i if action.verb == "pick" else LOCATIONS.index(loc)

        ep = run_episode(env, oracle_proposer(env), 11, select=oracle_slot)
        assert ep.success and all(s.executed == s.action for s in ep.steps)
        ep = run_episode(env, oracle_proposer(env), 11, select=lambda obs, action: 0)
        assert not ep.success and ep.steps[0].reason.startswith("slot 0")
    finally:
        env.close()
    assert load_selector(tmp_path).path == selector.path  # a model directory holding selector/
    (tmp_path / "empty").mkdir()
    with pytest.raises(BundleError, match="no selector bundle"):
        load_selector(tmp_path / "empty")
