"""The supervision a training config declares (DESIGN.md, "Supervision")."""

from __future__ import annotations

from pathlib import Path

from parl.supervision import declare, label
from parl.training.config import TrainConfig

ROOT = Path(__file__).resolve().parents[1]


def test_levels_follow_the_training_signals() -> None:
    assert declare({"dense_actions": 0, "reach_weight": 0.0})["levels"] == ["a"]
    assert declare({"dense_actions": 24, "reach_weight": 0.0})["label"] == "(a)+(b)"
    privileged = declare({"dense_actions": 24, "reach_weight": 1.0})
    assert privileged["label"] == "(a)+(b)+(c)" and privileged["privileged"] is True
    assert "reachability" in privileged["signals"]["c"]
    assert declare({"loss": {"dense_actions": 4, "reach_weight": 0.5}})["levels"] == ["a", "b", "c"]
    assert label(["a"]) == "(a)"


def test_headline_recipes_are_unprivileged_and_ablations_are_labelled() -> None:
    headline = sorted((ROOT / "training" / "babyai").glob("*.toml"))
    ablations = sorted((ROOT / "training" / "babyai" / "ablations").glob("*.toml"))
    assert headline and ablations
    for path in headline:
        assert not declare(TrainConfig.load(path).to_json())["privileged"], path.name
    for path in ablations:  # named for what they take away or add
        levels = declare(TrainConfig.load(path).to_json())["levels"]
        if path.stem.endswith("-reach-targets"):
            assert levels == ["a", "b", "c"], path.name
        else:
            assert path.stem.endswith("-demonstrations-only") and levels == ["a"], path.name
