"""Kitchen datasets: the appendix's collection procedure, the shared format, resume, bad files."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from parl.actions import AbstractAction
from parl.data import SCHEMA_VERSION, Dataset
from parl.data.cli import app
from parl.data.collect import collect
from parl.data.kitchen_demos import KitchenCollectConfig, _worker_world, collect_scene
from parl.data.kitchen_records import KitchenTrajectory
from parl.envs.kitchen import SCHEMA, KitchenWorld, SceneOptions, sample_scene
from parl.errors import DatasetError, InputError

CAMERA = {"width": 64, "height": 48}


def config(setting: str = "all-objects", scenes: int = 3, **kw) -> KitchenCollectConfig:
    return KitchenCollectConfig(setting, scenes, seed=7, shard_size=2, camera=CAMERA, **kw)


def groups(trajs: list[KitchenTrajectory]) -> list[tuple[KitchenTrajectory, list]]:
    """(main trajectory, its failure trajectories) in collection order."""
    out: list[tuple[KitchenTrajectory, list]] = []
    for t in trajs:
        if t.failure:
            out[-1][1].append(t)
        else:
            out.append((t, []))
    return out


def replay_world(cfg: KitchenCollectConfig, scene_index: int) -> KitchenWorld:
    """The scene as the collector built it (same seed, same draws)."""
    seed = cfg.seed + scene_index
    rng = np.random.default_rng([seed, 0x5CE7E])
    w = _worker_world()
    s = sample_scene(rng, SceneOptions(cfg.setting, **cfg.validated().options))
    w.build(s.layout, s.specs, s.locations, seed, rng)
    return w


@pytest.mark.parametrize("setting", ["all-objects", "sink"])
def test_collection_follows_the_appendix_and_labels_replay(setting):
    cfg = config(setting).validated()
    sink_share = []
    for scene in range(2):
        trajs = collect_scene(_worker_world(), cfg, scene)
        main = groups(trajs)
        assert len(main) == 3
        for m, failures in main:
            assert len(m.actions) == 6 and all(m.feasible) and m.success
            assert [a.verb for a in m.actions] == ["pick", "place"] * 3
            assert m.states.shape == (7, 11, 512, 6) and m.states.dtype == np.float16
            assert m.object_mask.shape == (7, 11) and m.object_mask[:, :5].all()
            assert np.array_equal(m.states[0], main[0][0].states[0])  # one initial state
            sink_share += ["sink" in a.args[1] for a in m.actions]
            w = replay_world(cfg, scene)
            snaps = [w.snapshot()]
            for k, a in enumerate(m.actions):
                assert m.labels[k, SCHEMA.action_index[a]]
                expected = {SCHEMA.action_index[b] for b in w.feasible_actions(k)}
                assert set(np.flatnonzero(m.labels[k])) == expected
                assert w.execute(a, k).success
                snaps.append(w.snapshot())
            for f in failures:
                assert f.failure and not f.success and f.feasible[-1] is False
                assert all(f.feasible[:-1]) and np.array_equal(f.states[-1], f.states[-2])
                n = len(f.actions) - 1  # actions kept before the failed probe
                j = next(j for j in range(7) if np.array_equal(f.states[0], m.states[j]))
                assert f.actions[:-1] == m.actions[j : j + n]
                w.restore(snaps[j + n])
                assert not w.check(f.actions[-1], j + n).success
                assert not f.labels[-1, SCHEMA.action_index[f.actions[-1]]]
                assert np.array_equal(f.labels[-1], m.labels[j + n])
        assert any(f for _, f in main) or scene == 0
    share = float(np.mean(sink_share))
    assert share > (0.4 if setting == "sink" else 0.0), share


def test_dataset_round_trip_parallel_resume_and_info(tmp_path):
    cfg = config(scenes=4)
    out = tmp_path / "ds"
    collect(out, cfg, workers=2, progress=False)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["domain"] == "kitchen" and meta["num_shards"] == 2
    expected = [t for s in range(4) for t in collect_scene(_worker_world(), cfg.validated(), s)]
    with Dataset(out) as ds:
        assert ds.domain == "kitchen" and ds.schema == SCHEMA and len(ds) == len(expected)
        for a, b in zip(expected, ds, strict=True):
            assert isinstance(b, KitchenTrajectory)
            assert a.actions == b.actions and a.feasible == b.feasible
            assert a.instruction == b.instruction and a.goal == b.goal
            assert np.array_equal(a.states, b.states)
            assert np.array_equal(a.object_mask, b.object_mask)
            assert np.array_equal(a.labels, b.labels) and b.labels.shape[1] == 360
        s = next(ds.samples())
        assert s.states.dtype == np.float32 and s.object_mask.shape == (len(s.states), 11)
        info = ds.info()
    assert info["domain"] == "kitchen" and info["state_shape"] == [11, 512, 6]
    assert info["scenes"] == 4 and 0 < info["label_feasible_ratio"] < 0.05
    assert info["infeasible"] == sum(not x for t in expected for x in t.feasible)
    # resume: drop a shard, collect again, the same data comes back
    before = (out / "shard-00001.h5").read_bytes()
    (out / "shard-00001.h5").unlink()
    with pytest.raises(DatasetError, match="incomplete"):
        Dataset(out)
    collect(out, cfg, workers=1, progress=False)
    with Dataset(out) as ds, h5py.File(out / "shard-00001.h5") as f:
        assert len(ds) == len(expected) and f.attrs["domain"] == "kitchen"
    assert len(before) > 0
    with pytest.raises(DatasetError, match="another config"):
        collect(out, config(scenes=5), workers=1, progress=False)


def test_other_versions_and_domains_are_refused(tmp_path):
    out = tmp_path / "ds"
    collect(out, config(scenes=1), workers=1, progress=False)
    shard = out / "shard-00000.h5"
    with h5py.File(shard, "r+") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    with pytest.raises(DatasetError, match="schema version"):
        Dataset(shard)
    with h5py.File(shard, "r+") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["domain"] = "minecraft"
    with pytest.raises(DatasetError, match="unknown dataset domain"):
        Dataset(shard)
    with h5py.File(shard, "r+") as f:
        f.attrs["domain"] = "babyai"
    with pytest.raises(DatasetError, match="mixes"):
        Dataset(out)  # meta.json says kitchen
    with pytest.raises(DatasetError, match="stores babyai states of shape \\[11, 512, 6\\]"):
        Dataset(shard)  # the same schema version, but not a BabyAI state


def test_the_datasets_state_shapes_are_the_envs():
    from parl.data.dataset import STATE_SHAPES
    from parl.envs import babyai, kitchen

    assert STATE_SHAPES == {"babyai": babyai.OBS_SHAPE, "kitchen": kitchen.OBS_SHAPE}


def test_bad_configs():
    with pytest.raises(InputError):
        config(scenes=0).validated()
    with pytest.raises(InputError, match="setting"):
        config(setting="garage").validated()
    with pytest.raises(InputError, match="failure_keep"):
        config(failure_keep=2.0).validated()
    with pytest.raises(InputError, match="sampling"):
        KitchenCollectConfig("sink", 1, camera={"sampling": "poisson"}).validated()


def test_cli_collect_kitchen_and_info(tmp_path):
    runner = CliRunner()
    out = tmp_path / "cli"
    args = ["collect-kitchen", "sink", str(out), "-n", "2", "-w", "1", "--quiet",
            "--width", "64", "--height", "48", "--split", "novel-combination/train"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["info", str(out)])
    assert res.exit_code == 0 and "kitchen sink" in res.output and "[11, 512, 6]" in res.output
    data = json.loads(runner.invoke(app, ["info", str(out), "--json"]).output)
    assert data["trajectories"] >= 6
    with Dataset(out) as ds:
        assert ds.config["options"]["withhold"] == ["red bowl"]
        assert all(
            AbstractAction.of("pick", "red bowl", "sink") != a for t in ds for a in t.actions
        )
    res = runner.invoke(app, ["collect-kitchen", "sink", str(tmp_path / "x"), "--split", "a/b"])
    assert res.exit_code == 2 and "unknown kitchen split" in res.output


def test_reused_renders_give_the_fresh_renders_data():
    """A world's render cache (images reused where no body in a camera's view moved) makes the
    same trajectories, byte for byte, as rendering every state afresh, and does reuse images."""
    config = KitchenCollectConfig("sink", 2, camera={"width": 96, "height": 72}).validated()
    fresh, cached = KitchenWorld(), KitchenWorld()
    fresh.render_cache = None
    try:
        for scene in range(2):
            a, b = collect_scene(fresh, config, scene), collect_scene(cached, config, scene)
            assert len(a) == len(b)
            for x, y in zip(a, b, strict=True):
                assert np.array_equal(x.states, y.states)
                assert np.array_equal(x.object_mask, y.object_mask)
                assert np.array_equal(x.labels, y.labels)
        assert cached.render_cache is not None and cached.render_cache.hits > 0
    finally:
        fresh.close()
        cached.close()


def test_a_small_build_splits_its_scenes_among_the_workers(tmp_path):
    """One shard of 3 scenes on 2 workers: the scenes are split between them and the shard the
    parent writes holds what one worker collects, in scene order."""
    cfg = KitchenCollectConfig("sink", 3, seed=7, shard_size=4, camera=CAMERA)
    out = tmp_path / "split"
    collect(out, cfg, workers=2, progress=False)
    expected = [t for s in range(3) for t in collect_scene(_worker_world(), cfg.validated(), s)]
    with Dataset(out) as ds:
        assert (
            len(ds) == len(expected)
            and json.loads((out / "meta.json").read_text())["num_shards"] == 1
        )
        for a, b in zip(expected, ds, strict=True):
            assert a.actions == b.actions and np.array_equal(a.states, b.states)
            assert np.array_equal(a.labels, b.labels)
