"""Kitchen interaction data, as the paper's appendix collects it, into the shared dataset format.

Per scene (seed ``seed + scene index``; the scene drawn by :func:`parl.envs.kitchen.sample_scene`
for the setting), ``trajectories_per_scene`` (3) trajectories of ``actions_per_trajectory`` (6)
abstract actions, each from the same initial state:

* at each step one action is chosen uniformly among the feasible ones (simulated); in **sink**
  with probability 1/2 among the sink-related feasible ones (picks from / places into the sink)
  when there are any;
* at each step one random action is also *tried* (a probe): with probability 1/2 uniform over all
  actions naming objects in the scene, else over those that fit the hand (picks when it is empty,
  places of the held object). A probe that fails becomes, with probability ``failure_keep``, a
  failure trajectory: the main trajectory's states from a uniformly drawn earlier step ``j`` up to
  this one, its actions from there, then the probe labelled infeasible (so failure trajectories
  have different lengths; the state after a failed action is the state before it). Probes that
  succeed are not recorded (that would cost a render per probe).

Every stored state also carries the simulated feasibility of all 360 schema actions (``labels``:
the feasible picks and places found by the simulator at that step; actions on absent objects are
infeasible). Each trajectory's instruction narrates its actions ("pick up the red bowl from the
sink, then place the red bowl on the left counter, ..."); its goal is its last action;
``plan_length`` is its number of actions; ``index`` is the scene index. Every state is rendered by
the six cameras and converted to slot point clouds (stored float16); the initial state is
rendered once per scene. Every choice derives from the seed, so a shard is reproducible.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from parl.actions import AbstractAction
from parl.data.kitchen_records import KitchenTrajectory, no_low_level
from parl.errors import InputError, ParlError

MAX_SCENE_TRIES = 50


@dataclass(frozen=True)
class KitchenCollectConfig:
    """A kitchen collection: ``options`` are SceneOptions keywords, ``camera`` CameraConfig's."""

    setting: str
    num_scenes: int
    seed: int = 0
    trajectories_per_scene: int = 3
    actions_per_trajectory: int = 6
    failure_keep: float = 0.5
    shard_size: int = 40
    options: dict[str, Any] = field(default_factory=dict)
    camera: dict[str, Any] = field(default_factory=dict)

    domain: ClassVar[str] = "kitchen"
    unit: ClassVar[str] = "scene"

    @property
    def num_trajectories(self) -> int:
        """The collection's unit count (scenes), as :func:`parl.data.collect.collect` expects."""
        return self.num_scenes

    @property
    def num_shards(self) -> int:
        return -(-self.num_scenes // self.shard_size)

    def validated(self) -> KitchenCollectConfig:
        from parl.envs.kitchen import CameraConfig, SceneOptions

        if self.num_scenes < 1:
            raise InputError(f"num_scenes must be positive, got {self.num_scenes}")
        if self.shard_size < 1:
            raise InputError(f"shard_size must be positive, got {self.shard_size}")
        if self.trajectories_per_scene < 1 or self.actions_per_trajectory < 1:
            raise InputError("trajectories_per_scene and actions_per_trajectory must be positive")
        if not 0.0 <= self.failure_keep <= 1.0:
            raise InputError(f"failure_keep must be in [0, 1], got {self.failure_keep}")
        opts = SceneOptions(self.setting, **self.options).to_json()
        opts.pop("setting")
        cam = asdict(CameraConfig(**self.camera))
        return KitchenCollectConfig(
            self.setting,
            self.num_scenes,
            self.seed,
            self.trajectories_per_scene,
            self.actions_per_trajectory,
            self.failure_keep,
            self.shard_size,
            opts,
            cam,
        )

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["options"] = {"setting": self.setting, **self.options}
        return data

    def shard_range(self, shard: int) -> tuple[int, int]:
        """The scenes ``lo .. hi`` of ``shard``."""
        lo = shard * self.shard_size
        return lo, min(self.num_scenes, lo + self.shard_size)

    def collect_part(self, lo: int, hi: int) -> list[KitchenTrajectory]:
        """The trajectories of scenes ``lo .. hi`` (in this process's world)."""
        world = _worker_world()
        return [t for s in range(lo, hi) for t in collect_scene(world, self, s)]

    def write_part_shard(self, directory: Path, shard: int, trajs: list[KitchenTrajectory]) -> int:
        """Write ``shard`` from its scenes' trajectories, in scene order; returns its scenes."""
        from parl.data.dataset import shard_name, write_shard

        lo, hi = self.shard_range(shard)
        attrs = {"shard": shard, "first_index": lo, "config": self.to_json(), "domain": "kitchen"}
        write_shard(directory / shard_name(shard), trajs, attrs)
        return hi - lo

    def collect_shard(self, directory: Path, shard: int) -> int:
        """Collect and write one shard of scenes; returns its number of scenes."""
        return self.write_part_shard(directory, shard, self.collect_part(*self.shard_range(shard)))


_WORLD: Any = None


def _worker_world():
    global _WORLD
    if _WORLD is None:
        from parl.envs.kitchen import KitchenWorld

        _WORLD = KitchenWorld()
    return _WORLD


def narrate(actions: list[AbstractAction]) -> str:
    """The instruction of a trajectory: its actions' sentences joined by ", then "."""
    from parl.envs.kitchen import describe

    return ", then ".join(describe(a) for a in actions)


def _probe(world, rng: np.random.Generator) -> AbstractAction:
    if rng.random() < 0.5:
        pool = world.candidate_actions()
    elif world.held is None:
        pool = [a for a in world.candidate_actions() if a.verb == "pick"]
    else:
        s = world.specs[world.held]
        pool = [
            a
            for a in world.candidate_actions()
            if a.verb == "place" and a.args[0] == {s.colour, s.category}
        ]
    return pool[int(rng.integers(0, len(pool)))]


def _choose(
    setting: str, feasible: list[AbstractAction], rng: np.random.Generator
) -> AbstractAction:
    if setting == "sink":
        sink = [a for a in feasible if "sink" in a.args[1]]
        if sink and rng.random() < 0.5:
            return sink[int(rng.integers(0, len(sink)))]
    return feasible[int(rng.integers(0, len(feasible)))]


def _trajectory(
    index: int,
    seed: int,
    actions: list[AbstractAction],
    feasible: list[bool],
    states: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    failure: bool,
) -> KitchenTrajectory:
    points = np.stack([s[0] for s in states])
    return KitchenTrajectory(
        index=index,
        seed=seed,
        instruction=narrate(actions),
        goal=actions[-1],
        plan_length=len(actions),
        actions=list(actions),
        feasible=list(feasible),
        states=points,
        success=not failure,
        failure=failure,
        object_mask=np.stack([s[1] for s in states]),
        labels=np.stack([s[2] for s in states]),
        **no_low_level(points),
    )


def collect_scene(world, config: KitchenCollectConfig, scene_index: int) -> list[KitchenTrajectory]:
    """The trajectories of one scene (main ones first, each followed by its failures)."""
    from parl.envs.kitchen import SCHEMA, CameraConfig, SceneOptions, observe, sample_scene

    seed = config.seed + scene_index
    rng = np.random.default_rng([seed, 0x5CE7E])
    options = SceneOptions(config.setting, **config.options)
    for _ in range(MAX_SCENE_TRIES):
        scene = sample_scene(rng, options)
        world.build(scene.layout, scene.specs, scene.locations, seed, rng)
        if world.specs:
            break
    else:
        raise ParlError(f"scene {scene_index}: no object could be placed")
    camera = CameraConfig(**config.camera)

    def state(t: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Point clouds, mask, and the feasibility of every action as step ``k``."""
        obs = observe(world, camera, np.random.default_rng([seed, 0x0B5, t, k]))
        labels = np.zeros(len(SCHEMA.actions), bool)
        for a in world.feasible_actions(k):
            labels[SCHEMA.action_index[a]] = True
        return obs.points.astype(np.float16), obs.object_mask, labels

    initial, s0 = world.snapshot(), state(0, 0)
    out: list[KitchenTrajectory] = []
    for t in range(config.trajectories_per_scene):
        world.restore(initial)
        states, actions = [s0], []
        failures = []
        for k in range(config.actions_per_trajectory):
            labels = states[-1][2]  # the feasibility of every action as step k
            probe = _probe(world, rng)
            if not labels[SCHEMA.action_index[probe]] and rng.random() < config.failure_keep:
                j = int(rng.integers(0, k + 1))
                acts = [*actions[j:], probe]
                feas = [True] * (len(acts) - 1) + [False]
                failures.append(
                    _trajectory(scene_index, seed, acts, feas, [*states[j:], states[-1]], True)
                )
            feasible = [SCHEMA.actions[i] for i in np.flatnonzero(labels)]
            if not feasible:
                break
            action = _choose(config.setting, feasible, rng)
            if not world.execute(action, k).success:
                raise ParlError(f"scene {scene_index}: feasible {action} failed to execute")
            actions.append(action)
            states.append(state(t + 1, k + 1))
        if actions:
            out.append(
                _trajectory(scene_index, seed, actions, [True] * len(actions), states, False)
            )
        out.extend(failures)
    return out
