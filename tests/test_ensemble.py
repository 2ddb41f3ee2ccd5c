"""Ensembles of bundles (``parl.ensemble``): composed graphs equal their members combined, an
ensemble of one model twice plans as the model does, and bad members are refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import parl
from parl.bundle import load_bundle
from parl.ensemble import build_ensemble
from parl.errors import InputError
from parl.planning.onnx_model import OnnxModel


@pytest.fixture(scope="module")
def members(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    import make_bundles

    out = tmp_path_factory.mktemp("members")
    paths = []
    for seed in (0, 1):
        (out / str(seed)).mkdir()
        paths.append(make_bundles.make_grid(out / str(seed), seed=seed))
    return paths


def _observations(n: int, seed: int) -> np.ndarray:
    import make_bundles

    rng = np.random.default_rng(seed)
    return rng.integers(0, 6, size=(n, *make_bundles.GRID_OBS)).astype(np.float32)


def test_graphs_equal_the_members_combined(members, tmp_path) -> None:
    path = build_ensemble(members, tmp_path / "ens", observations=_observations(4, 0))
    ens, parts = load_bundle(path), [OnnxModel(load_bundle(p)) for p in members]
    whole = OnnxModel(ens)
    assert ens.latent_shape[-1] == sum(load_bundle(p).latent_shape[-1] for p in members)
    obs = _observations(6, 1)  # not the scenes the build checked on
    table = np.asarray(ens.schema.token_table)
    actions = table[np.random.default_rng(3).integers(0, len(table), size=len(obs))]
    lat = [m.encode(obs) for m in parts]
    joint = whole.encode(obs)
    np.testing.assert_allclose(joint, np.concatenate(lat, axis=-1), atol=1e-6)

    per_member = [m.feasibility_all(z) for m, z in zip(parts, lat, strict=True)]
    assert not np.allclose(per_member[0], per_member[1], atol=1e-3)  # members differ
    np.testing.assert_allclose(whole.feasibility_all(joint), np.mean(per_member, axis=0), atol=1e-6)
    pairs = [m.feasibility(z, actions) for m, z in zip(parts, lat, strict=True)]
    np.testing.assert_allclose(whole.feasibility(joint, actions), np.mean(pairs, axis=0), atol=1e-6)
    rolled = [m.transition(z, actions) for m, z in zip(parts, lat, strict=True)]
    np.testing.assert_allclose(
        whole.transition(joint, actions), np.concatenate(rolled, axis=-1), atol=1e-6
    )
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest["training"]["combine"] == "mean"
    assert [m["training"]["seed"] for m in manifest["training"]["members"]] == [0, 1]
    assert max(manifest["parity"]["max_abs_diff"].values()) <= manifest["parity"]["tolerance"]


def test_a_model_twice_plans_as_the_model(members, tmp_path) -> None:
    path = build_ensemble([members[0]] * 2, tmp_path / "twice", observations=_observations(4, 0))
    alone, twice = parl.load(members[0]), parl.load(path)
    obs = _observations(5, 2)
    settings = {"beam_width": 6, "horizon": 4, "accept_threshold": 0.5}
    for i, o in enumerate(obs):
        goal = alone.schema.actions[(5 * i) % len(alone.schema.actions)]
        a, b = alone.plan(o, goal, **settings), twice.plan(o, goal, **settings)
        assert a.actions == b.actions
        np.testing.assert_allclose(a.scores, b.scores, atol=1e-6)


def test_bad_members_are_refused(members, object_bundle, tmp_path) -> None:
    obs = _observations(4, 0)
    with pytest.raises(InputError, match="at least 2"):
        build_ensemble(members[:1], tmp_path / "one", observations=obs)
    with pytest.raises(InputError, match="object bundles"):
        build_ensemble([object_bundle, object_bundle], tmp_path / "obj", observations=obs)
    with pytest.raises(InputError, match="cannot join"):
        build_ensemble([members[0], "babyai/key-door"], tmp_path / "mixed", observations=obs)
    with pytest.raises(InputError, match="overwrite"):
        build_ensemble(members, members[1], observations=obs)
    with pytest.raises(InputError, match="example observations"):
        build_ensemble(members, tmp_path / "noobs")


def test_cli_builds_a_babyai_ensemble_and_bundle_describes_it(tmp_path) -> None:
    from typer.testing import CliRunner

    from parl.cli import app
    from parl.eval.random_bundle import make_random_bundle

    members = [str(make_random_bundle(tmp_path / f"m{s}", seed=s)) for s in (0, 1)]
    runner = CliRunner()
    res = runner.invoke(app, ["ensemble", *members, "--out", str(tmp_path / "ens")])
    assert res.exit_code == 0, res.output
    assert "ensemble of 2 (mean)" in res.output
    res = runner.invoke(app, ["bundle", str(tmp_path / "ens")])
    assert res.exit_code == 0 and "parity against the members" in res.output
    res = runner.invoke(app, ["ensemble", members[0], "--out", str(tmp_path / "one")])
    assert res.exit_code == 2 and "at least 2 member bundles" in res.output
