"""On-policy trajectories: what the environment did with a trained bundle's own plans.

Demonstrations and exploration trajectories show states and actions the planner seldom meets:
its failures come from states it drives itself into (carrying a distractor, standing in a room it
should not have entered) and from actions the model wrongly believes feasible there. Running the
closed loop (:func:`parl.planning.closed_loop.run_episode`) on *training-split* tasks and recording
each executed action with its outcome gives those states and labels (DAgger-style data
aggregation); training on demonstrations plus these trajectories corrects the model where the
search exploits its errors.

Each episode ends after ``plan_length`` successful actions (the task's shortest plan), so no
recorded state lies more successful actions from the start than a demonstration of the same
task: a longer-steps training split still shows at most its plan lengths. An episode is cut at
every failed action into trajectories that each end with at most one infeasible action (the
training rollout stops there), the next starting from the state the failure left. States only:
the low-level segments are not stored.

A collection is a :class:`OnPolicyCollectConfig` run by :func:`parl.data.collect.collect`
(parallel, resumable, atomic shards); shard ``s`` holds the trajectories of episodes
``s * shard_size ...`` (seed ``seed + j``), so its trajectory count varies.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from parl.data.records import Trajectory
from parl.errors import InputError


@dataclass(frozen=True)
class OnPolicyCollectConfig:
    """Closed-loop episodes of ``bundle`` on ``setting`` tasks (``options``: TaskOptions)."""

    setting: str  # BabyAI setting of the tasks
    num_trajectories: int  # number of episodes (each gives one or more trajectories)
    bundle: str  # the bundle whose planner acts
    seed: int = 0  # episode j uses seed + j (keep clear of the demonstrations' and test seeds)
    shard_size: int = 500  # episodes per shard
    options: dict[str, Any] = field(default_factory=dict)  # TaskOptions keywords (the split)
    beam_width: int = 16  # search settings of the acting planner
    horizon: int = 8
    accept_threshold: float = 0.9
    dedupe: bool = False
    domain: str = "babyai"
    unit: str = "episode"

    def validated(self) -> OnPolicyCollectConfig:
        from parl.envs.babyai import TaskOptions

        if self.num_trajectories < 1:
            raise InputError(
                f"the number of episodes must be positive, got {self.num_trajectories}"
            )
        if self.shard_size < 1:
            raise InputError(f"shard_size must be positive, got {self.shard_size}")
        if not (Path(self.bundle) / "manifest.json").exists():
            raise InputError(f"{self.bundle} is not a bundle directory (no manifest.json)")
        full = TaskOptions.create(self.setting, **self.options).to_json()
        full.pop("setting")
        return replace(self, options=full)

    @property
    def num_shards(self) -> int:
        return -(-self.num_trajectories // self.shard_size)

    def search(self):
        from parl.planner import SearchSettings

        return SearchSettings(
            beam_width=self.beam_width,
            horizon=self.horizon,
            accept_threshold=self.accept_threshold,
            dedupe=self.dedupe,
        )

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["options"] = {"setting": self.setting, **self.options}
        data["kind"] = "on-policy"
        return data

    def collect_shard(self, directory: Path, shard: int) -> int:
        """Run and write the episodes of one shard; returns the number of episodes."""
        from parl.data.dataset import shard_name, write_shard

        env, source = _worker(self)
        lo = shard * self.shard_size
        hi = min(self.num_trajectories, lo + self.shard_size)
        trajectories = [
            t for j in range(lo, hi) for t in episode_trajectories(env, source, self.seed + j, j)
        ]
        attrs = {"shard": shard, "first_index": lo, "config": self.to_json()}
        write_shard(directory / shard_name(shard), trajectories, attrs)
        return hi - lo


_WORKER: Any = None


def _worker(config: OnPolicyCollectConfig):
    """This process's env and plan source (built once per config)."""
    global _WORKER
    if _WORKER is None or _WORKER[0] != config:
        from parl.envs.babyai import make
        from parl.planner import Planner
        from parl.planning.sources import BundleSource

        search = config.search()
        source = BundleSource(Planner(config.bundle, settings=search), search)
        _WORKER = (config, make(config.setting, **config.options), source)
    return _WORKER[1], _WORKER[2]


def episode_trajectories(env: Any, source: Any, seed: int, index: int = 0) -> list[Trajectory]:
    """Run one capped closed-loop episode and cut it into trajectories at failed actions."""
    from parl.envs.babyai import goal_action
    from parl.planning.closed_loop import run_episode

    u = env.unwrapped
    _, info = env.reset(seed=seed)
    seen: list[tuple[np.ndarray, Any]] = []

    def record(step: Any, proposal: Any) -> None:
        seen.append((u.last_obs.copy(), proposal.actions[0]))

    episode = run_episode(env, seed, source, max_feasible=int(info["plan_length"]), on_step=record)
    executed = [s for s in episode.trace if s.action]
    if executed and executed[-1].cut_off:  # the step limit, not the action, ended it
        executed.pop()
    states = [obs for obs, _ in seen[: len(executed)]]
    states.append(seen[len(executed)][0] if len(seen) > len(executed) else u.last_obs.copy())
    goal, shape = goal_action(u), states[0].shape
    out, start = [], 0
    for i, step in enumerate(executed):
        if step.feasible and i + 1 < len(executed):
            continue
        n = i + 1 - start
        out.append(
            Trajectory(
                index=index,
                seed=seed,
                instruction=episode.mission,
                goal=goal,
                plan_length=episode.plan_length,
                actions=[action for _, action in seen[start : i + 1]],
                feasible=[s.feasible for s in executed[start : i + 1]],
                states=np.stack(states[start : i + 2]).astype(np.uint8),
                low_observations=np.zeros((0, *shape), np.uint8),
                low_actions=np.zeros(0, np.int8),
                segments=np.zeros(n + 1, np.int64),
                success=episode.success and i + 1 == len(executed),
                failure=not step.feasible,
            )
        )
        start = i + 1
    return out
