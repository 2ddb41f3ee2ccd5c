"""``torchrun --nproc_per_node 2`` trains the tiny config with DDP over gloo on CPU."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

from parl.data.collect import CollectConfig, collect
from parl.training.checkpoint import load_checkpoint

ROOT = Path(__file__).resolve().parents[1]


def test_torchrun_two_processes(tmp_path):
    data = tmp_path / "data"
    config = CollectConfig("key-door", 64, seed=3, failure_prob=0.3, shard_size=64)
    collect(data, config, workers=1, progress=False)
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        "29531",
        "-m",
        "parl.training.train",
        str(ROOT / "training" / "tiny.toml"),
        f"--dataset={data}",
        f"--out-dir={out}",
        "--dump-params",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = load_checkpoint(out / "last.pt")
    assert ckpt["world_size"] == 2
    assert all(torch.isfinite(torch.tensor(h["val_loss"])) for h in ckpt["history"])
    assert ckpt["history"][-1]["val_loss"] < ckpt["history"][0]["val_loss"] * 1.5
    ranks = [torch.load(out / f"params-rank{r}.pt") for r in (0, 1)]
    for k, v in ranks[0].items():
        assert torch.equal(v, ranks[1][k]), k
        assert torch.equal(v, ckpt["model"][k]), k


def test_torchrun_trains_the_object_model(tmp_path):
    """The kitchen object model's trainer under ``torchrun --nproc_per_node 2``: both ranks end
    with the same parameters, those of the checkpoint."""
    from parl.data.kitchen_demos import KitchenCollectConfig

    data = tmp_path / "data"
    config = KitchenCollectConfig(
        "all-objects",
        6,
        seed=3,
        shard_size=3,
        camera={"width": 64, "height": 48},
        options={"withhold": ["red bowl"]},
    )  # fmt: skip  (the scenes test_kitchen_model trains on)
    collect(data, config, workers=1, progress=False)
    out = tmp_path / "run"
    recipe = tmp_path / "tiny-objects.toml"
    recipe.write_text(
        'architecture = "objects"\nname = "tiny-objects"\nepochs = 2\nbatch_size = 8\n'
        "val_fraction = 0.2\ndense_actions = 8\nthreads = 1\n"
        "progress = false\n[model]\ndim = 32\nheads = 2\nencoder_points = 32\n"
        "point_widths = [16, 32]\nencoder_layers = 1\ntransition_layers = 1\n"
        "feasibility_layers = 1\n"
    )
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
        "--master_port", "29533", "-m", "parl.training.objects", str(recipe),
        f"--dataset={data}", f"--out-dir={out}", "--dump-params",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = load_checkpoint(out / "last.pt", "objects")
    assert ckpt["world_size"] == 2 and ckpt["epoch"] == 2
    ranks = [torch.load(out / f"params-rank{r}.pt") for r in (0, 1)]
    for k, v in ranks[0].items():
        assert torch.equal(v, ranks[1][k]), k
        assert torch.equal(v, ckpt["model"][k]), k
