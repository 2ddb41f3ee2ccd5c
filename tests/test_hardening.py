"""Issue 17: garbage at the boundary is refused with a parl error naming the problem, bundles
cannot read outside themselves, and no input kills the process (each case of the issue is one
test here; the Rust core's own tests cover the loader and the memory estimate)."""

from __future__ import annotations

import json
import os
import shutil
import time

import numpy as np
import pytest

import parl
from parl import BundleError, InputError, SchemaError
from parl.bundle import load_bundle

GOAL = parl.AbstractAction.of("open", "red door")


@pytest.fixture(scope="module")
def grid(grid_bundle):
    return parl.load(grid_bundle)


@pytest.fixture(scope="module")
def objects(object_bundle):
    return parl.load(object_bundle)


@pytest.fixture
def grid_copy(grid_bundle, tmp_path):
    return shutil.copytree(grid_bundle, tmp_path / "grid")


def zeros(planner) -> np.ndarray:
    return np.zeros(planner.bundle.observation_shape, np.float32)


def edit_manifest(path, **changes) -> None:
    m = json.loads((path / "manifest.json").read_text())
    m.update(changes)
    (path / "manifest.json").write_text(json.dumps(m))


# ----- 1. validation at the boundary --------------------------------------------------------------


def test_the_export_declares_input_ranges(grid, objects) -> None:
    lo, hi = grid.bundle.manifest["input_range"]["observation"]
    assert (lo, hi) == (0.0, 15.0)
    latents = grid.encode(np.random.default_rng(0).integers(0, 6, (8, 13, 13, 4)))
    lat_lo, lat_hi = grid.bundle.manifest["input_range"]["latent"]
    assert lat_lo < latents.min() and latents.max() < lat_hi
    assert "observation" not in objects.bundle.manifest["input_range"]  # no declared encoding
    assert "latent" in objects.bundle.manifest["input_range"]


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 1e30, -1.0])
def test_garbage_observations_are_refused_naming_the_entry(grid, value) -> None:
    obs = zeros(grid)
    obs[2, 3, 1] = value
    with pytest.raises(InputError, match=r"observation 0 has .* at index \[2, 3, 1\].*\[0, 15\]"):
        grid.plan(obs, GOAL)
    with pytest.raises(InputError, match=r"observation 1 has"):
        grid.plan_batch(np.stack([zeros(grid), obs]), [GOAL, GOAL])
    with pytest.raises(InputError, match=r"observation 0 has"):
        grid.encode(obs[None])
    # The values the range allows plan.
    assert grid.plan(np.full_like(obs, 15.0), GOAL).stats["evaluations"] > 0


@pytest.mark.parametrize("value", [np.nan, np.inf, 1e30, -1e7])
def test_without_a_declared_range_non_finite_and_huge_values_are_still_refused(
    grid_copy, value
) -> None:
    m = json.loads((grid_copy / "manifest.json").read_text())
    del m["input_range"]  # as in the bundles exported before input ranges
    (grid_copy / "manifest.json").write_text(json.dumps(m))
    planner = parl.load(grid_copy)
    obs = zeros(planner)
    obs[0, 0, 0] = value
    with pytest.raises(InputError, match="finite and at most 1e6 in magnitude"):
        planner.plan(obs, GOAL)
    latent = planner.encode(zeros(planner)[None])
    latent[0, 0, 0, 0] = value
    with pytest.raises(InputError, match="latent 0 has"):
        planner.plan_batch(latent, [GOAL], from_latents=True)
    obs[0, 0, 0] = -1.0  # unusual but finite and bounded: planned
    assert planner.plan(obs, GOAL).stats["evaluations"] > 0


def test_garbage_latents_are_refused(grid, objects) -> None:
    latent = grid.encode(zeros(grid)[None])
    for value in (1e30, np.nan, -np.inf):
        bad = latent.copy()
        bad[0, 5, 1, 2] = value
        with pytest.raises(InputError, match=r"latent 0 has .* at index \[5, 1, 2\]"):
            grid.plan_batch(bad, [GOAL], from_latents=True)
    plan = grid.plan_batch(latent, [GOAL], from_latents=True)[0]
    assert plan == grid.plan(zeros(grid), GOAL)
    flat = grid.plan_batch(latent.reshape(1, -1), [GOAL], from_latents=True)[0]
    assert flat == plan


def test_the_declared_latent_range_holds_latents_a_trained_model_rolls() -> None:
    """On a shipped model, the range the export would declare (from the parity check's
    held-out latents) holds the latents its transition rolls from them, 8 steps deep."""
    from parl.bundle import latent_range
    from parl.planning.onnx_model import OnnxModel
    from parl.training.export import held_out_observations

    bundle = load_bundle("babyai/key-door")
    model = OnnxModel(bundle)
    latents = model.encode(held_out_observations("key-door"))
    lo, hi = latent_range(latents)
    table = np.asarray(bundle.schema.token_table, np.int64)
    rng = np.random.default_rng(0)
    rolled = np.repeat(latents, 4, axis=0)
    for _ in range(8):
        rolled = model.transition(rolled, table[rng.integers(0, len(table), len(rolled))])
        assert lo < rolled.min() and rolled.max() < hi


def test_object_latents_with_a_short_mask_are_an_input_error_not_a_panic(objects) -> None:
    n = objects.bundle.num_objects
    latent = objects.encode(np.zeros((1, *objects.bundle.observation_shape)), np.ones((1, n)))
    goal = objects.schema.actions[0]
    with pytest.raises(InputError, match=f"object mask has 3 entries, expected {n}"):
        objects.plan_batch(latent, [goal], masks=np.ones((1, 3), bool), from_latents=True)
    with pytest.raises(InputError, match="needs an object mask"):
        objects.plan_batch(latent, [goal], from_latents=True)
    # The binding itself refuses, whatever its caller passes.
    flat = latent.reshape(1, -1)
    with pytest.raises(InputError, match="object masks have 3 values, expected 1 x 6"):
        objects._core.plan_batch(
            flat,
            np.ones((1, 3), bool),
            [(goal.verb, [sorted(a) for a in goal.args])],
            [[]],
            objects.settings.as_dict(),
            True,
        )
    assert objects.plan_batch(latent, [goal], masks=np.ones((1, n), bool), from_latents=True)


@pytest.mark.parametrize("bad", [-1, 1.5, "8", None, True, 2**70])
def test_bad_integer_settings_are_input_errors_in_python_and_in_the_binding(grid, bad) -> None:
    with pytest.raises(InputError, match="beam_width must be an integer of at least 1"):
        grid.plan(zeros(grid), GOAL, beam_width=bad)
    settings = {**grid.settings.as_dict(), "beam_width": bad}
    obs = zeros(grid).reshape(1, -1)
    with pytest.raises(InputError, match="beam_width must be an integer of at least 1"):
        grid._core.plan_batch(obs, None, [(GOAL.verb, [["red", "door"]])], [[]], settings, False)


def test_bad_arguments_of_the_binding_are_input_errors(grid) -> None:
    obs = zeros(grid).reshape(1, -1)
    goals = [(GOAL.verb, [["red", "door"]])]
    s = grid.settings.as_dict()
    with pytest.raises(InputError, match="search setting prune is missing"):
        grid._core.plan_batch(obs, None, goals, [[]], {k: v for k, v in s.items() if k != "prune"})
    with pytest.raises(InputError, match="excluded action -1 is not an action index"):
        grid._core.plan_batch(obs, None, goals, [[-1]], s)
    with pytest.raises(InputError, match="excludes must be a list of lists"):
        grid._core.plan_batch(obs, None, goals, "x", s)
    with pytest.raises(InputError, match="goals must be a list"):
        grid._core.plan_batch(obs, None, [None], [[]], s)
    with pytest.raises(InputError, match="takes no object mask"):
        grid._core.plan_batch(obs, np.ones((1, 3), bool), goals, [[]], s)
    with pytest.raises(InputError, match="memory_budget_mb must be an integer of at least 1"):
        grid._core.plan_batch(obs, None, goals, [[]], {**s, "memory_budget_mb": 0})


def test_a_goal_of_none_or_another_type_names_what_a_goal_may_be(grid) -> None:
    for bad in (None, 3, 2.5, b"open", {"verb": "open"}, object()):
        with pytest.raises(SchemaError, match="a goal is an AbstractAction, a sentence"):
            grid.plan(zeros(grid), bad)
    with pytest.raises(SchemaError, match="at most 4 words or token ids"):
        grid.plan(zeros(grid), ["open"] * 100)
    with pytest.raises(InputError, match="goals must be a list of goals"):
        grid.plan_batch(zeros(grid)[None], "open the red door")


def test_garbage_excludes_name_the_entry(grid) -> None:
    for bad, needle in [
        ("garbage", "exclude is a list of actions"),
        (["garbage"], "excluded entry 'garbage' is not an action of the schema"),
        ([parl.AbstractAction.of("fly", "red key")], "excluded entry .*fly.* is not an action"),
        ([-1], "excluded action index -1 is outside 0..23"),
        ([24], "excluded action index 24 is outside"),
        ([True], "excluded entry True"),
    ]:
        with pytest.raises(SchemaError, match=needle):
            grid.plan(zeros(grid), GOAL, exclude=bad)
    first = grid.plan(zeros(grid), GOAL).indices[0]
    again = grid.plan(zeros(grid), GOAL, exclude=[first, grid.schema.actions[first]])
    assert again.indices[:1] != (first,)
    assert grid.plan(zeros(grid), GOAL, exclude=None) == grid.plan(zeros(grid), GOAL)


def test_planning_from_no_observations_is_an_input_error(grid) -> None:
    empty = np.zeros((0, *grid.bundle.observation_shape), np.float32)
    with pytest.raises(InputError, match="no observations to plan from"):
        grid.plan_batch(empty, [])
    with pytest.raises(InputError, match="no latents to plan from"):
        grid.plan_batch(np.zeros((0, 16, 7, 7), np.float32), [], from_latents=True)
    with pytest.raises(InputError, match="no observations to plan from"):
        grid._core.plan_batch(
            np.zeros((0, 13 * 13 * 4), np.float32), None, [], [], grid.settings.as_dict()
        )
    with pytest.raises(InputError, match="cannot read the observations"):
        grid.plan_batch([[1.0], [1.0, 2.0]], [GOAL, GOAL])


def test_threads_are_bounded_by_the_machine(grid_bundle) -> None:
    from parl import _core
    from parl.planner import MAX_THREADS, machine_threads

    limit = machine_threads()
    assert 1 <= limit <= min(MAX_THREADS, os.cpu_count() or 1)
    with pytest.raises(InputError, match=rf"threads must be an integer in 1\.\.{limit}"):
        parl.load(grid_bundle, threads=10**6)
    with pytest.raises(InputError, match=rf"threads must be an integer in 1\.\.{limit}"):
        parl.load(grid_bundle, threads=limit + 1)
    assert parl.load(grid_bundle, threads=limit).threads == limit
    # The Rust core refuses too (a caller of the binding, or of the crate).
    with pytest.raises(InputError, match="threads must be at most"):
        _core.Planner(str(grid_bundle), 10**6)
    with pytest.raises(InputError, match="threads must be a non-negative integer"):
        _core.Planner(str(grid_bundle), -1)


def test_a_stored_thread_count_above_the_machine_is_clamped(grid_copy) -> None:
    from parl.planner import machine_threads

    edit_manifest(grid_copy, search={"threads": 64})
    assert parl.load(grid_copy).threads == machine_threads()


def test_goal_sentences_are_capped_and_parsed_in_linear_time(grid) -> None:
    from parl.language import parse
    from parl.language.goal import MAX_GOAL_CHARS

    huge = "pick up the red key " * 500_000  # 10 MB
    t = time.perf_counter()
    with pytest.raises(InputError, match=f"at most {MAX_GOAL_CHARS} characters, got 10000000"):
        grid.plan(zeros(grid), huge)
    assert time.perf_counter() - t < 1.0
    # The longest allowed goal parses quickly.
    step = "pick up the red key, then "
    sentence = step * ((MAX_GOAL_CHARS - 20) // len(step)) + "open the red door"
    assert len(sentence) <= MAX_GOAL_CHARS
    t = time.perf_counter()
    assert grid.plan(zeros(grid), sentence).goal == GOAL
    assert time.perf_counter() - t < 2.0
    # The parser itself is linear, even in unknown words (each named once, the first few
    # with hints): ten times the text takes about ten times as long, never a hundred.
    rng = np.random.default_rng(0)

    def unknown_words(n: int) -> str:
        letters = rng.integers(0, 26, (n, 6)) + ord("a")
        return " ".join(bytes(row.astype(np.uint8)).decode() for row in letters)

    def seconds(text: str) -> float:
        t = time.perf_counter()
        with pytest.raises(parl.UnknownWordError, match="and \\d+ more"):
            parse(text)
        return time.perf_counter() - t

    small, large = seconds(unknown_words(3_000)), seconds(unknown_words(30_000))
    assert large < max(30 * small, 0.5), (small, large)


# ----- 2. bundles contained -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "file, needle",
    [
        ("/etc/passwd", "absolute path"),
        ("../../etc/passwd", "a path with '..'"),
        ("../../no/such/file", "a path with '..'"),
        ("sub/../feasibility.onnx", "a path with '..'"),
    ],
)
def test_graph_paths_outside_the_bundle_are_refused_before_opening(grid_copy, file, needle):
    m = json.loads((grid_copy / "manifest.json").read_text())
    m["graphs"]["feasibility"]["file"] = file
    (grid_copy / "manifest.json").write_text(json.dumps(m))
    for load in (load_bundle, parl.load):
        with pytest.raises(BundleError, match=f"graphs.feasibility.file.*{needle}") as info:
            load(grid_copy)
        assert "protobuf" not in str(info.value)  # nothing was opened: no hint what exists


def test_symbolic_links_leaving_the_bundle_are_refused(grid_copy, tmp_path) -> None:
    outside = tmp_path / "outside.onnx"
    shutil.copy(grid_copy / "feasibility.onnx", outside)
    (grid_copy / "feasibility.onnx").unlink()
    (grid_copy / "feasibility.onnx").symlink_to(outside)
    with pytest.raises(BundleError, match="graphs.feasibility.file.*symbolic link") as leaving:
        parl.load(grid_copy)
    (grid_copy / "feasibility.onnx").unlink()
    (grid_copy / "feasibility.onnx").symlink_to(tmp_path / "missing.onnx")
    with pytest.raises(BundleError, match="symbolic link") as dangling:
        parl.load(grid_copy)
    assert str(leaving.value) == str(dangling.value)  # no hint whether the target exists
    # A link that stays inside the bundle is followed.
    (grid_copy / "feasibility.onnx").unlink()
    shutil.copy(outside, grid_copy / "real.onnx")
    (grid_copy / "feasibility.onnx").symlink_to("real.onnx")
    assert parl.load(grid_copy).plan(np.zeros((13, 13, 4), np.float32), GOAL)
    # The manifest itself may not lead out either.
    shutil.move(grid_copy / "manifest.json", tmp_path / "manifest.json")
    (grid_copy / "manifest.json").symlink_to(tmp_path / "manifest.json")
    with pytest.raises(BundleError, match="manifest.json is a symbolic link"):
        load_bundle(grid_copy)


def test_an_oversized_manifest_is_refused(grid_copy) -> None:
    path = grid_copy / "manifest.json"
    with open(path, "r+b") as f:
        f.truncate(100 * 2**20)  # 100 MB (sparse: quick to write)
    t = time.perf_counter()
    with pytest.raises(BundleError, match="manifest.json is a file of 104857600 bytes, over"):
        load_bundle(grid_copy)
    assert time.perf_counter() - t < 1.0


@pytest.mark.parametrize(
    "field, value, needle",
    [
        ("format", 1, "field 'format' must be a string, got a number"),
        ("domain", None, "field 'domain' must be a string, got null"),
        ("schema", "babyai", "field 'schema' must be a JSON object, got a string"),
        ("schema", {"verbs": 3}, "field 'schema'"),
        ("observation_shape", "13x13x4", "field 'observation_shape' must be an array"),
        ("observation_shape", [13, "13", 4], r"field 'observation_shape\[1\]' must be an integer"),
        ("latent_shape", [16, 7.5, 7], r"field 'latent_shape\[1\]'"),
        ("latent_shape", [2**20, 2**20], "holds more than"),
        ("num_objects", "6", "field 'num_objects' must be an integer"),
        ("graphs", ["encoder.onnx"], "field 'graphs' must be a JSON object, got an array"),
        ("graphs", {"encoder": "encoder.onnx"}, "field 'graphs.encoder' must be a JSON object"),
        ("search", [1], "field 'search' must be a JSON object"),
        ("supervision", "a", "field 'supervision' must be a JSON object"),
        ("input_range", {"observation": [15, 0]}, "field 'input_range.observation'"),
        ("input_range", {"action": [0, 1]}, "field 'input_range.action' is not a known range"),
    ],
)
def test_wrong_json_types_in_a_manifest_are_bundle_errors_naming_the_field(
    grid_copy, field, value, needle
) -> None:
    edit_manifest(grid_copy, **{field: value})
    with pytest.raises(BundleError, match=needle):
        load_bundle(grid_copy)


def test_deeply_nested_manifests_are_bundle_errors_not_recursion_errors(grid_copy) -> None:
    text = (grid_copy / "manifest.json").read_text()
    nested = text.replace(
        '"training": {', '"deep": ' + "[" * 100_000 + "]" * 100_000 + ', "training": {'
    )
    (grid_copy / "manifest.json").write_text(nested)
    with pytest.raises(BundleError, match="not valid JSON: recursion limit exceeded"):
        load_bundle(grid_copy)


def test_wrong_graph_entry_types_name_the_field(grid_copy) -> None:
    m = json.loads((grid_copy / "manifest.json").read_text())
    m["graphs"]["encoder"]["file"] = 7
    (grid_copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="field 'graphs.encoder.file' must be a string"):
        load_bundle(grid_copy)
    m["graphs"]["encoder"] = {"file": "encoder.onnx", "inputs": ["obs"], "outputs": ["latent"]}
    (grid_copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="field 'graphs.encoder.inputs'"):
        load_bundle(grid_copy)


def test_both_formats_load_and_the_all_actions_graph_is_contained(grid_copy) -> None:
    m = json.loads((grid_copy / "manifest.json").read_text())
    assert m["format"] == "parl-bundle/2" and "feasibility_all" in m["graphs"]
    plan = parl.load(grid_copy).plan(np.zeros((13, 13, 4), np.float32), GOAL)
    m["graphs"]["feasibility_all"]["file"] = "../feasibility_all.onnx"
    (grid_copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="graphs.feasibility_all.file.*'..'"):
        load_bundle(grid_copy)
    m["graphs"]["feasibility_all"]["file"] = "feasibility_all.onnx"
    m["format"] = "parl-bundle/1"
    (grid_copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(BundleError, match="graphs.feasibility_all.*added in format.*parl-bundle/2"):
        load_bundle(grid_copy)  # format 1 has no such graph
    del m["graphs"]["feasibility_all"]
    (grid_copy / "manifest.json").write_text(json.dumps(m))
    assert load_bundle(grid_copy).manifest["format"] == "parl-bundle/1"
    by_pair = parl.load(grid_copy).plan(np.zeros((13, 13, 4), np.float32), GOAL)
    assert by_pair.indices == plan.indices


# ----- 3. memory bounded --------------------------------------------------------------------------


def test_a_search_over_the_memory_budget_is_refused_with_the_figure() -> None:
    planner = parl.load("babyai/key-door")
    obs = zeros(planner)
    t = time.perf_counter()
    with pytest.raises(InputError, match=r"about \d+\.\d GiB .*memory budget of 4096 MiB"):
        planner.plan(obs, "open the red door", beam_width=10**6, exhaustive=True, horizon=5)
    assert time.perf_counter() - t < 2.0
    small = parl.load("babyai/key-door", memory_budget_mb=1)
    with pytest.raises(InputError, match="memory budget of 1 MiB"):
        small.plan(obs, "open the red door", beam_width=4096)
    with pytest.raises(InputError, match="memory_budget_mb must be an integer of at least 1"):
        parl.load("babyai/key-door", memory_budget_mb=0)
    assert planner.plan(obs, "open the red door").stats["evaluations"] > 0
