"""Bad input gives a clear exception of the parl hierarchy, never a crash."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

import parl
from parl import BundleError, InputError, ModelError, SchemaError, UnknownWordError
from parl.bundle import load_bundle
from parl.cli import app
from parl.models.export import _export
from parl.planning.onnx_model import OnnxModel


@pytest.fixture
def grid_copy(grid_bundle, tmp_path):
    return shutil.copytree(grid_bundle, tmp_path / "grid")


@pytest.fixture(scope="module")
def planner(grid_bundle):
    return parl.load(grid_bundle)


def obs(planner):
    return np.zeros(planner.bundle.observation_shape, np.float32)


def test_wrong_observation_shape_or_dtype(planner) -> None:
    goal = parl.AbstractAction.of("open", "red door")
    with pytest.raises(InputError, match=r"shape \(13, 13\).*expects \(13, 13, 4\)"):
        planner.plan(np.zeros((13, 13), np.float32), goal)
    with pytest.raises(InputError, match="dtype"):
        planner.plan(np.full(planner.bundle.observation_shape, "a"), goal)
    with pytest.raises(InputError, match="takes no object mask"):
        planner.plan(obs(planner), goal, mask=np.ones(3, bool))


def test_object_bundle_needs_a_mask(object_bundle) -> None:
    planner = parl.load(object_bundle)
    o = np.zeros(planner.bundle.observation_shape, np.float32)
    with pytest.raises(InputError, match="object mask"):
        planner.plan(o, planner.schema.actions[0])
    with pytest.raises(InputError, match="object mask has 4 entries, expected 6"):
        planner.plan(o, planner.schema.actions[0], mask=np.ones(4, bool))


def test_bad_goals(planner) -> None:
    with pytest.raises(UnknownWordError, match="'crimson'"):
        planner.plan(obs(planner), parl.AbstractAction.of("pick-up", "crimson key"))
    with pytest.raises(UnknownWordError, match="'fly'"):
        planner.plan(obs(planner), ["fly", "red", "key"])
    with pytest.raises(SchemaError, match="takes 1 argument"):
        planner.plan(obs(planner), parl.AbstractAction.of("pick-up", "red", "key"))
    with pytest.raises(SchemaError, match="outside the vocabulary"):
        planner.plan(obs(planner), [1, 99])


def test_bad_search_settings(planner) -> None:
    goal = parl.AbstractAction.of("open", "red door")
    for name, bad in [
        ("beam_width", 0),
        ("beam_width", -1),
        ("beam_width", 1.5),
        ("beam_width", True),
        ("horizon", 0),
        ("transition_batch", 0),
        ("max_batch", "8"),
    ]:
        with pytest.raises(InputError, match=f"{name} must be an integer of at least 1"):
            planner.plan(obs(planner), goal, **{name: bad})
    for bad in (-0.1, 1.5, "0.9", None):
        with pytest.raises(InputError, match="accept_threshold must be in"):
            planner.plan(obs(planner), goal, accept_threshold=bad)
    for bad in (-0.1, 1.5, True):
        with pytest.raises(InputError, match="first_action_floor must be in"):
            planner.plan(obs(planner), goal, first_action_floor=bad)
    with pytest.raises(InputError, match="dedupe must be true or false"):
        planner.plan(obs(planner), goal, dedupe="yes")
    with pytest.raises(InputError, match="distinct_actions must be true or false"):
        planner.plan(obs(planner), goal, distinct_actions=1)
    with pytest.raises(InputError, match="unknown search settings"):
        planner.plan(obs(planner), goal, beam=3)
    with pytest.raises(InputError, match=r"threads must be an integer in 1\.\.\d+ \(the CPUs"):
        parl.load(planner.bundle.path, threads=10**6)
    with pytest.raises(InputError, match="settings must be a SearchSettings"):
        parl.load(planner.bundle.path, settings={"beam_width": 4})


def test_bundle_missing_a_file(grid_copy) -> None:
    (grid_copy / "transition.onnx").unlink()
    with pytest.raises(BundleError, match="transition.onnx"):
        parl.load(grid_copy)
    (grid_copy / "manifest.json").unlink()
    with pytest.raises(BundleError, match="no manifest.json"):
        parl.load(grid_copy)
    with pytest.raises(BundleError, match="no bundle directory"):
        parl.load(grid_copy / "nowhere")


def test_corrupt_onnx_file(grid_copy) -> None:
    (grid_copy / "feasibility.onnx").write_bytes(b"not a model at all")
    with pytest.raises(BundleError, match="feasibility.onnx"):
        parl.load(grid_copy)
    with pytest.raises(BundleError, match="feasibility.onnx"):
        OnnxModel(load_bundle(grid_copy))


def edit_manifest(path, **changes) -> None:
    m = json.loads((path / "manifest.json").read_text())
    m.update(changes)
    (path / "manifest.json").write_text(json.dumps(m))


def test_manifest_that_disagrees_with_its_graphs(grid_copy) -> None:
    edit_manifest(grid_copy, latent_shape=[16, 6, 6])
    with pytest.raises(BundleError, match="latent"):
        parl.load(grid_copy)  # the Rust core's check
    with pytest.raises(BundleError, match="latent"):
        OnnxModel(load_bundle(grid_copy))  # the Python side's check, when the graphs open
    res = CliRunner().invoke(app, ["bundle", str(grid_copy)])
    assert res.exit_code == 2 and "latent" in res.output
    edit_manifest(grid_copy, latent_shape=[16, 7, 7], observation_shape=[13, 13, 3])
    with pytest.raises(BundleError, match="observation"):
        parl.load(grid_copy)
    edit_manifest(grid_copy, observation_shape=[13, 13, 4], format="parl-bundle/0")
    with pytest.raises(BundleError, match="parl-bundle/1.*parl-bundle/2"):
        parl.load(grid_copy)


class NanFeasibility(torch.nn.Module):
    def forward(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return latent.mean(dim=(1, 2, 3)) * float("nan") + action[:, 0].float() * 0


def test_model_returning_nan(grid_copy) -> None:
    lat = torch.zeros(2, 16, 7, 7)
    act = torch.ones(2, 4, dtype=torch.int64)
    _export(
        NanFeasibility(),
        (lat, act),
        grid_copy / "feasibility.onnx",
        ["latent", "action"],
        "feasibility",
    )
    from parl.models.export import AllActions

    table = parl.load(grid_copy).schema.token_table
    _export(
        AllActions(NanFeasibility(), table),
        (lat,),
        grid_copy / "feasibility_all.onnx",
        ["latent"],
        "feasibility",
    )
    planner = parl.load(grid_copy)
    with pytest.raises(ModelError, match="returned NaN"):
        planner.plan(np.zeros((13, 13, 4), np.float32), parl.AbstractAction.of("open", "red door"))


def test_export_fails_on_non_finite_outputs(tmp_path) -> None:
    """NaN differences fail the parity check (``NaN <= tolerance`` is false, but ``max`` may
    skip a NaN), and no manifest with a NaN in it (invalid JSON) is left behind."""
    from parl.envs.babyai import SCHEMA, make
    from parl.language import discover_schema
    from parl.models.export import export_bundle
    from parl.models.grid import GridModel, GridModelConfig

    torch.manual_seed(0)
    model = GridModel(GridModelConfig(channels=8, encoder_dilations=(1, 2), flood_steps=4)).eval()
    env = make("key-door")
    observations = np.stack([env.reset(seed=s)[0] for s in range(4)]).astype(np.float32)
    with pytest.raises(BundleError, match="the feasibility, feasibility_all graph gave non-finite"):
        export_bundle(
            tmp_path / "b",
            encoder=model.encoder,
            feasibility=NanFeasibility(),
            transition=model.transition,
            schema=discover_schema([[a] for a in SCHEMA.actions]),
            observation_shape=observations.shape[1:],
            example_observations=observations,
            domain="babyai",
        )
    assert json.loads((tmp_path / "b" / "manifest.json").read_text())["parity"] == {}


def test_a_rust_panic_becomes_a_model_error() -> None:
    from parl import _core

    with pytest.raises(ModelError, match="internal error in the planner: deliberate test panic"):
        _core._panic_for_tests()
