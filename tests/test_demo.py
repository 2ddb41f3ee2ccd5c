"""``parl demo``: closed loop on a Key-Door test scene, printed plans, a captioned GIF."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from typer.testing import CliRunner

from parl.cli import app
from parl.demo import run_demo
from parl.errors import BundleError, InputError
from parl.eval.frames import BANNER


@pytest.fixture(scope="module")
def babyai_bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from parl.eval.random_bundle import make_random_bundle

    return make_random_bundle(tmp_path_factory.mktemp("babyai") / "bundle")


def test_demo_writes_a_captioned_gif(tmp_path: Path, babyai_bundle: Path) -> None:
    lines: list[str] = []
    episode, gif = run_demo(babyai_bundle, tmp_path / "out" / "demo.gif", echo=lines.append)
    assert gif.is_file()
    frames = imageio.mimread(gif)
    assert len(frames) >= 2
    assert frames[0].shape[:2] == (13 * 24 + BANNER, 13 * 24)
    banner = np.asarray(frames[0])[:BANNER, :, :3]
    assert (banner < 100).any() and (banner > 200).any()  # dark text on white
    text = "\n".join(lines)
    assert "Key-Door (longer steps) test task (seed 1000000)" in text
    assert "plan 1: score" in text and "feasibility" in text
    assert f"{episode.steps} low-level steps" in text
    assert episode.plan_length >= 5


def test_demo_cli_with_a_bundle(tmp_path: Path, babyai_bundle: Path) -> None:
    out = tmp_path / "d.gif"
    res = CliRunner().invoke(app, ["demo", "--bundle", str(babyai_bundle), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.is_file() and "wrote" in res.output
    args = ["demo", "--bundle", str(babyai_bundle), "--out", str(out), "--no-revisit-mask"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output


def test_revisit_masks_are_refused_for_a_kitchen(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="revisit masks are a BabyAI closed-loop option"):
        run_demo("kitchen/sink", tmp_path / "x.gif", echo=lambda s: None, revisit_mask=True)


def test_an_unknown_shipped_name_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(BundleError, match="no shipped model 'babyai/nothing'; shipped: babyai/"):
        run_demo("babyai/nothing", tmp_path / "x.gif", echo=lambda s: None)


def test_demo_refuses_another_domain(tmp_path: Path, object_bundle: Path) -> None:
    with pytest.raises(BundleError, match="domain 'babyai'"):
        run_demo(object_bundle, tmp_path / "x.gif", echo=lambda s: None)


def test_demo_runs_each_setting_and_reads_it_from_the_bundle(
    tmp_path: Path, babyai_bundle: Path
) -> None:
    from parl.bundle import load_bundle
    from parl.demo import demo_setting

    lines: list[str] = []
    run_demo(babyai_bundle, tmp_path / "tc.gif", setting="two-corridors", echo=lines.append)
    assert lines[0] == f"high level: the planner {babyai_bundle}"  # another setting's model
    assert "Two-Corridors (longer steps) test task" in lines[1]
    bundle = load_bundle(babyai_bundle)
    assert demo_setting("babyai/all-objects-red-key", bundle) == "all-objects-red-key"
    red_key = {"setting": "all-objects", "options": {"withhold": ["red key"]}}
    manifest = {**bundle.manifest, "data": {"collection": red_key}}
    assert demo_setting(babyai_bundle, replace(bundle, manifest=manifest)) == "all-objects-red-key"


def test_the_kitchen_demo_outlines_what_each_action_acts_on(tmp_path: Path) -> None:
    """``parl demo --model kitchen/sink --learned-policy``: a Sink test task planned by the shipped
    model and executed by its learned selector; every planning frame outlines the selected body."""
    import imageio.v3 as iio

    lines: list[str] = []
    res = CliRunner().invoke(
        app,
        ["demo", "--model", "kitchen/sink", "--learned-policy", "--out", str(tmp_path / "k.gif")],
    )
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("sink-new-environment test task (seed 3000000)")
    assert any(line.strip().startswith("executed (pick") for line in lines)
    frames = iio.imread(tmp_path / "k.gif", index=None)
    first = frames[0][..., :3].astype(int)
    magenta = (first[..., 0] > 230) & (first[..., 1] < 40) & (first[..., 2] > 230)
    assert magenta.sum() > 40  # the outline of the object the first pick acts on
