"""Parallel, resumable collection of BabyAI demonstrations into a dataset directory.

Trajectory ``j`` (0 <= j < num_trajectories) is always the episode of seed ``seed + j`` and lives
in shard ``j // shard_size``. Workers each write whole shards atomically (temporary file, then
rename), so an interrupted run leaves only complete shards; running the same command again skips
them and collects the rest: nothing is duplicated or lost. A directory collected with a different
config is refused.

The same machinery runs the kitchen collection: a config object with a ``collect_shard(directory,
shard)`` method (and ``domain``, ``unit``) is collected through it
(:class:`parl.data.kitchen_demos.KitchenCollectConfig`, whose unit is the scene).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from parl.data.dataset import FORMAT, META, SCHEMA_VERSION, open_shard, shard_name, write_shard
from parl.errors import DatasetError, InputError


@dataclass(frozen=True)
class CollectConfig:
    """What to collect: ``options`` are :class:`parl.envs.babyai.TaskOptions` keywords."""

    setting: str
    num_trajectories: int
    seed: int = 0
    failure_prob: float = 0.2
    shard_size: int = 1000
    options: dict[str, Any] = field(default_factory=dict)
    detour_prob: float = 0.0  # chance of a distractor pick-up before each step (0: plans only)
    explore_prob: float = 0.0  # share of exploration trajectories (plan prefix, random actions)

    def validated(self) -> CollectConfig:
        from parl.envs.babyai import TaskOptions

        if self.num_trajectories < 1:
            raise InputError(f"num_trajectories must be positive, got {self.num_trajectories}")
        if self.shard_size < 1:
            raise InputError(f"shard_size must be positive, got {self.shard_size}")
        if not 0.0 <= self.failure_prob <= 1.0:
            raise InputError(f"failure_prob must be in [0, 1], got {self.failure_prob}")
        if not 0.0 <= self.detour_prob <= 1.0:
            raise InputError(f"detour_prob must be in [0, 1], got {self.detour_prob}")
        if not 0.0 <= self.explore_prob <= 1.0:
            raise InputError(f"explore_prob must be in [0, 1], got {self.explore_prob}")
        opts = TaskOptions.create(self.setting, **self.options)
        full = opts.to_json()
        full.pop("setting")
        return CollectConfig(
            self.setting,
            self.num_trajectories,
            self.seed,
            self.failure_prob,
            self.shard_size,
            full,
            self.detour_prob,
            self.explore_prob,
        )

    @property
    def num_shards(self) -> int:
        return -(-self.num_trajectories // self.shard_size)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["options"] = {"setting": self.setting, **self.options}
        for key in ("detour_prob", "explore_prob"):  # older datasets resume unchanged
            if not data[key]:
                del data[key]
        return data


_ENV: Any = None


def _worker_env(config: CollectConfig):
    global _ENV
    if _ENV is None or _ENV[0] != config:
        from parl.envs.babyai import make

        _ENV = (config, make(config.setting, **config.options))
    return _ENV[1]


def collect_shard(config: CollectConfig, directory: Path, shard: int) -> int:
    """Collect and write one shard; returns its number of trajectories."""
    from parl.data.demos import collect_trajectory

    env = _worker_env(config)
    lo = shard * config.shard_size
    hi = min(config.num_trajectories, lo + config.shard_size)
    trajs = [
        collect_trajectory(
            env,
            config.seed + j,
            config.failure_prob,
            index=j,
            detour_prob=config.detour_prob,
            explore_prob=config.explore_prob,
        )
        for j in range(lo, hi)
    ]
    attrs = {"shard": shard, "first_index": lo, "config": config.to_json()}
    write_shard(directory / shard_name(shard), trajs, attrs)
    return hi - lo


def _run_shard(args: tuple[Any, Path, int]) -> int:
    config, directory, shard = args
    if hasattr(config, "collect_shard"):
        return int(config.collect_shard(directory, shard))
    return collect_shard(config, directory, shard)


def _prepare(directory: Path, config: Any) -> list[int]:
    """Create or check ``meta.json``; remove stale temporaries; return the shards still to do."""
    directory.mkdir(parents=True, exist_ok=True)
    meta_path = directory / META
    meta = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "domain": getattr(config, "domain", "babyai"),
        "num_shards": config.num_shards,
        "config": config.to_json(),
    }
    if meta_path.exists():
        from parl.data.dataset import read_meta

        old = read_meta(directory)
        if old.get("config") != meta["config"]:
            raise DatasetError(
                f"{directory} holds a collection with another config; use a new directory\n"
                f"  there: {json.dumps(old.get('config'))}\n  asked: {json.dumps(meta['config'])}"
            )
    else:
        tmp = directory / f".{META}.tmp"
        tmp.write_text(json.dumps(meta, indent=2))
        os.replace(tmp, meta_path)
    for stale in directory.glob(".shard-*.tmp"):
        stale.unlink()
    todo = []
    for s in range(config.num_shards):
        path = directory / shard_name(s)
        if path.exists():
            try:
                f = open_shard(path)
                ok = int(f.attrs["first_index"]) == s * config.shard_size
                f.close()
                if ok:
                    continue
            except DatasetError:
                pass
            path.unlink()
        todo.append(s)
    return todo


def collect(directory: str | Path, config: Any, workers: int = 2, progress: bool = True) -> Path:
    """Collect ``config`` into ``directory`` with ``workers`` processes, resuming if started."""
    directory = Path(directory)
    config = config.validated()
    todo = _prepare(directory, config)
    done = config.num_trajectories - sum(
        min(config.num_trajectories, (s + 1) * config.shard_size) - s * config.shard_size
        for s in todo
    )
    bar = tqdm(
        total=config.num_trajectories,
        initial=done,
        unit=getattr(config, "unit", "demo"),
        disable=not progress,
        desc=f"{config.setting} -> {directory.name}",
    )
    if workers > 1 and 0 < len(todo) < workers and hasattr(config, "collect_part"):
        _collect_parts(directory, config, todo, workers, bar)
        bar.close()
        return directory
    jobs = [(config, directory, s) for s in todo]
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            bar.update(_run_shard(job))
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs))) as pool:
            for n in pool.imap_unordered(_run_shard, jobs):
                bar.update(n)
    bar.close()
    return directory


def _run_part(args: tuple[Any, int, int, int]) -> tuple[int, int, int, list]:
    config, shard, lo, hi = args
    return shard, lo, hi, config.collect_part(lo, hi)


def _collect_parts(directory: Path, config: Any, todo: list[int], workers: int, bar) -> None:
    """Fewer shards to do than workers (a small kitchen build): split each shard's scenes
    among the workers, and write each shard here once all its parts are back (the same shard
    as one worker writes: its scenes' trajectories in scene order)."""
    parts: list[tuple[Any, int, int, int]] = []
    for s in todo:
        lo, hi = config.shard_range(s)
        pieces = min(hi - lo, -(-workers // len(todo)))
        cuts = [lo + (hi - lo) * k // pieces for k in range(pieces + 1)]
        parts += [(config, s, a, b) for a, b in zip(cuts, cuts[1:], strict=False) if b > a]
    got: dict[int, dict[int, list]] = {s: {} for s in todo}
    left = {s: sum(1 for p in parts if p[1] == s) for s in todo}
    ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(parts))) as pool:
        for shard, lo, hi, trajs in pool.imap_unordered(_run_part, parts):
            got[shard][lo] = trajs
            left[shard] -= 1
            bar.update(hi - lo)
            if not left[shard]:
                ordered = [t for k in sorted(got[shard]) for t in got[shard][k]]
                config.write_part_shard(directory, shard, ordered)
                del got[shard]
