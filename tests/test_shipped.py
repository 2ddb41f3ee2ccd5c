"""Shipped models by name, and the search settings a bundle stores."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import parl
from parl import BundleError
from parl.cli import app
from parl.models.shipped import DEFAULT_MODEL, resolve_bundle, shipped_models
from parl.planner import SearchSettings

STORED = {"beam_width": 3, "horizon": 4, "accept_threshold": 0.9, "dedupe": True, "threads": 2}


@pytest.fixture
def stored_bundle(grid_bundle, tmp_path) -> Path:
    """The fixture grid bundle with search settings stored in its manifest."""
    path = shutil.copytree(grid_bundle, tmp_path / "grid")
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["search"] = STORED
    (path / "manifest.json").write_text(json.dumps(manifest))
    return path


def test_every_shipped_model_loads_by_name_with_its_stored_settings() -> None:
    names = shipped_models()
    assert DEFAULT_MODEL in names
    assert {f"babyai/{s}" for s in ("key-door", "all-objects", "two-corridors")} <= set(names)
    for name in names:
        planner = parl.load(name)
        manifest = planner.bundle.manifest
        assert "search" in manifest, f"{name} stores no search settings"
        stored = dict(manifest["search"])
        assert planner.threads == stored.pop("threads", 1)
        assert planner.settings == SearchSettings(**stored)
        assert manifest["supervision"]["label"].startswith("(a)")
        assert not manifest["supervision"]["privileged"], f"{name} is trained on privileged targets"


def test_planner_uses_the_stored_settings_unless_told(stored_bundle) -> None:
    planner = parl.load(stored_bundle)
    assert planner.settings == SearchSettings(
        beam_width=3, horizon=4, accept_threshold=0.9, dedupe=True
    )
    assert planner.threads == 2
    obs = np.zeros(planner.bundle.observation_shape, np.float32)
    goal = planner.schema.actions[0]
    stored = planner.plan(obs, goal)
    told = planner.plan(obs, goal, beam_width=3, horizon=4, accept_threshold=0.9, dedupe=True)
    assert (
        stored.indices == told.indices and stored.stats["evaluations"] == told.stats["evaluations"]
    )
    assert stored.accepted == (stored.found and stored.score >= 0.9)
    other = parl.load(stored_bundle, threads=1, settings=SearchSettings(beam_width=1))
    assert other.settings.beam_width == 1 and other.threads == 1


@pytest.mark.parametrize(
    "search, message",
    [
        ({"beam_width": -1}, "beam_width must be an integer"),
        ({"beam": 8}, "unknown search settings: beam"),
        ({"threads": 0}, "threads must be an integer"),
        ([8], "'search' must be a JSON object"),
    ],
)
def test_a_bad_stored_search_names_the_field(stored_bundle, search, message) -> None:
    manifest = json.loads((stored_bundle / "manifest.json").read_text())
    manifest["search"] = search
    (stored_bundle / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match=message):
        parl.load(stored_bundle)


def test_unknown_shipped_name_lists_the_shipped_ones() -> None:
    with pytest.raises(
        BundleError, match=r"no shipped model 'babyai/nope'; shipped: .*babyai/key-door"
    ):
        resolve_bundle("babyai/nope")


def test_cli_stores_search_settings_that_the_planner_then_uses(stored_bundle) -> None:
    res = CliRunner().invoke(
        app,
        [
            "bundle",
            str(stored_bundle),
            "--store-search",
            "beam_width=5",
            "--store-search",
            "dedupe=false",
        ],
    )
    assert res.exit_code == 0, res.output
    assert '"beam_width": 5' in res.output and "supervision: not declared" in res.output
    planner = parl.load(stored_bundle)
    assert planner.settings.beam_width == 5 and planner.settings.dedupe is False
    assert planner.settings.horizon == 4  # the other stored settings are kept
    mode = (stored_bundle / "manifest.json").stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask, oct(mode)  # as readable as any file written here
    bad = CliRunner().invoke(app, ["bundle", str(stored_bundle), "--store-search", "horizon=-2"])
    assert bad.exit_code == 2 and "error: " in bad.output and "Traceback" not in bad.output
    assert parl.load(stored_bundle).settings.horizon == 4  # nothing written on a refusal


def test_the_default_model_plans_from_another_directory(tmp_path) -> None:
    code = (
        "import numpy as np, parl; p = parl.load('babyai/key-door');"
        " from parl.envs.babyai import make, goal_action;"
        " env = make('key-door'); env.reset(seed=3);"
        " plan = p.plan(env.unwrapped.last_obs.astype(np.float32), goal_action(env.unwrapped));"
        " print(p.settings.beam_width, plan.found)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    stored = parl.load("babyai/key-door").settings
    assert out.stdout.split() == [str(stored.beam_width), "True"]
