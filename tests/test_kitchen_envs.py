"""Kitchen observations and gymnasium envs: point-cloud accuracy, determinism, splits, bad input."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from parl.actions import AbstractAction as A
from parl.envs.kitchen import (
    NUM_SLOTS,
    OBS_SHAPE,
    SCHEMA,
    CameraConfig,
    KitchenWorld,
    SceneOptions,
    make,
    observe,
    sample_scene,
    shortest_plan,
    split_options,
)
from parl.envs.kitchen.audit import surface_errors
from parl.errors import InputError, SchemaError, UnknownWordError
from parl.language import goal_from_sentence

SMALL = {"width": 96, "height": 72}


@pytest.fixture(scope="module")
def world():
    w = KitchenWorld()
    yield w
    w.close()


def build(world: KitchenWorld, seed: int, **options) -> None:
    rng = np.random.default_rng(seed)
    s = sample_scene(rng, SceneOptions(**options))
    world.build(s.layout, s.specs, s.locations, seed, rng)


@pytest.mark.parametrize("size", [(160, 120), (96, 72)])
def test_point_clouds_lie_within_2mm_of_the_true_surfaces(world, size):
    errs = []
    for seed in range(3):
        build(world, seed, setting="sink" if seed else "all-objects", min_objects=4)
        obs = observe(world, CameraConfig(*size), np.random.default_rng(seed))
        assert obs.points.shape == OBS_SHAPE and obs.points.dtype == np.float32
        n = 5 + len(world.bodies)
        assert obs.object_mask[:5].all() and not obs.object_mask[n:].any()
        assert not obs.points[~obs.object_mask].any()
        errs.append(surface_errors(world, obs, stride=2))
    errs = np.concatenate(errs)
    assert len(errs) > 5000 and errs.max() < 0.002, errs.max()


def test_point_colours_are_the_object_colours(world):
    from parl.envs.kitchen.geometry import COLOURS
    from parl.envs.kitchen.objects import COLOUR_NAMES

    palette = np.asarray([COLOURS[c][:3] for c in COLOUR_NAMES])
    palette /= np.linalg.norm(palette, axis=1, keepdims=True)
    for seed in range(4):
        build(world, 7 + seed, min_objects=4)
        obs = observe(world, CameraConfig(160, 120), np.random.default_rng(0))
        for i, spec in enumerate(world.specs):
            rgb = obs.points[5 + i, :, 3:]
            # nearest colour by direction (shading scales brightness; caps are white)
            nearest = np.argmax(
                rgb @ palette.T / (np.linalg.norm(rgb, axis=1, keepdims=True) + 1e-6), 1
            )
            votes = np.bincount(nearest, minlength=len(COLOUR_NAMES))
            assert COLOUR_NAMES[int(np.argmax(votes))] == spec.colour, (spec, votes)


def test_same_seed_same_point_clouds_in_another_world_and_process(world):
    def cloud(w: KitchenWorld) -> np.ndarray:
        build(w, 42, setting="sink")
        return observe(w, CameraConfig(**SMALL), np.random.default_rng(5)).points

    first = cloud(world)
    build(world, 3)  # another scene in between
    assert np.array_equal(first, cloud(world))
    other = KitchenWorld()
    assert np.array_equal(first, cloud(other))
    other.close()
    code = (
        "import numpy as np, sys, hashlib\n"
        "from parl.envs.kitchen import KitchenWorld, SceneOptions, sample_scene, observe\n"
        "from parl.envs.kitchen import CameraConfig\n"
        "w = KitchenWorld(); rng = np.random.default_rng(42)\n"
        "s = sample_scene(rng, SceneOptions(setting='sink'))\n"
        "w.build(s.layout, s.specs, s.locations, 42, rng)\n"
        "pts = observe(w, CameraConfig(96, 72), np.random.default_rng(5)).points\n"
        "sys.stdout.write(hashlib.sha256(pts.tobytes()).hexdigest())\n"
    )
    import hashlib

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith(hashlib.sha256(first.tobytes()).hexdigest())


def test_env_reset_is_deterministic_and_the_plan_succeeds():
    for setting in ("all-objects", "sink"):
        env = make(setting, **SMALL)
        for seed in range(4):
            obs, info = env.reset(seed=seed)
            again, info2 = env.reset(seed=seed)
            assert info == info2 and np.array_equal(obs["points"], again["points"])
            assert goal_from_sentence(info["mission"]) == env.goal
            lengths = {2} if setting == "all-objects" else {2, 4}
            assert len(env.plan) in lengths
            for i, a in enumerate(env.plan):
                obs, reward, term, trunc, step_info = env.step(SCHEMA.action_index[a])
                assert step_info["feasible"], step_info
                assert (reward == 1.0) == term == (i == len(env.plan) - 1)
            assert not trunc
        env.close()


def test_sink_tasks_include_blocked_sinks():
    env = make("sink", **SMALL)
    lengths = []
    for seed in range(30):
        env.reset(seed=seed)
        lengths.append(len(env.plan))
    assert 4 in lengths and 2 in lengths
    env.close()


@pytest.mark.parametrize("env_id", ["parl/Kitchen-AllObjects-v0", "parl/Kitchen-Sink-v0"])
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id, width=64, height=48)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["object_mask"].shape == (NUM_SLOTS,)
    env.close()


def test_truncation_after_five_steps_and_absent_objects_are_infeasible():
    env = make("all-objects", **SMALL)
    env.reset(seed=0)
    present = {s.name for s in env.world.specs}
    absent = next(a for a in SCHEMA.actions if " ".join(a._display[0]) not in present)
    for k in range(5):
        _, reward, term, trunc, info = env.step(SCHEMA.action_index[absent])
        assert reward == 0 and not term and not info["feasible"]
        assert "no " in info["reason"] and "in this scene" in info["reason"]
        assert trunc == (k == 4)
    env.close()


def test_picture_for_gifs():
    env = make("sink", render_mode="rgb_array", decor=True, **SMALL)
    env.reset(seed=1)
    img = env.render()
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8 and img.std() > 10
    images = env.camera_images()
    assert len(images) == 6 and images["sink"].rgb.shape == (72, 96, 3)
    assert images["front"].seg.shape == images["front"].depth.shape == (72, 96)
    env.close()


def test_splits():
    assert split_options("new-environment", "test") == {"family": "heldout", "variants": (2,)}
    paper = split_options("paper", "train")
    assert paper["family"] == "train" and paper["withhold"] == ("red bowl",)
    train = make("all-objects", **SMALL, **split_options("novel-combination", "train"))
    test = make("all-objects", **SMALL, **split_options("novel-combination", "test"))
    new = make("sink", **SMALL, **split_options("new-environment", "test"))
    for seed in range(8):
        train.reset(seed=seed)
        assert "red bowl" not in {s.name for s in train.world.specs}
        _, info = test.reset(seed=seed)
        assert test.goal == A.of("place", "red bowl", next(iter(test.goal.args[1])))
        new.reset(seed=seed)
        assert new.world.layout.family == "heldout"
        assert {s.variant for s in new.world.specs} == {2}
    for env in (train, test, new):
        env.close()


def test_bad_input_gives_clear_errors(world):
    build(world, 0)
    with pytest.raises(UnknownWordError, match="purple"):
        world.resolve(A.of("pick", "purple bowl", "sink"))
    with pytest.raises(UnknownWordError, match="garage"):
        world.resolve(A.of("place", "red bowl", "garage"))
    with pytest.raises(SchemaError):
        world.resolve(A.of("open", "red bowl", "sink"))
    with pytest.raises(SchemaError, match="two location"):
        world.resolve(A.of("pick", "red bowl", "sink cabinet"))
    with pytest.raises(SchemaError, match="cannot fill argument 1"):
        world.resolve(A.of("pick", "red sink", "cabinet"))
    present = {s.name for s in world.specs}
    missing = next(f"{c} {t}" for c in ("red", "green", "blue") for t in ("bowl", "pan", "mug")
                   if f"{c} {t}" not in present)  # fmt: skip
    with pytest.raises(InputError, match="there is no"):
        world.execute(A.of("pick", missing, "sink"), strict=True)
    assert not world.execute(A.of("pick", missing, "sink")).success
    with pytest.raises(SchemaError, match="not a complete action"):
        world.resolve(A.of("pick", "bowl", "sink"))
    with pytest.raises(UnknownWordError, match="bowel"):
        shortest_plan(world, A.of("place", "red bowel", "sink"))
    with pytest.raises(InputError, match="setting"):
        make("garage")
    env = make("sink", **SMALL)
    with pytest.raises(InputError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(InputError, match="outside"):
        env.step(360)
    env.close()
    with pytest.raises(InputError, match="family"):
        make("sink", family="mansion")
    with pytest.raises(UnknownWordError, match="bowel"):
        make("sink", withhold=["red bowel"])
    with pytest.raises(InputError, match="at least"):
        CameraConfig(4, 4)
    with pytest.raises(InputError, match="split"):
        split_options("longer-steps", "train")
