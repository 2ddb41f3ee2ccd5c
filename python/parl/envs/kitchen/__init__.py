"""Kitchen-Worlds-style 3-D kitchens in PyBullet: All-Objects and Sink.

Importing this package registers ``parl/Kitchen-AllObjects-v0`` and ``parl/Kitchen-Sink-v0``
with gymnasium (keywords of :class:`~parl.envs.kitchen.base.KitchenEnv`: ``family``,
``variants``, ``withhold``, ``require``, camera ``width``/``height``/``sampling``,
``max_steps``, ...; :func:`split_options` gives the paper's splits).

* **Kitchens** (:mod:`~parl.envs.kitchen.layout`): procedural, with the five locations
  left-counter, right-counter, top-shelf, sink (open basin) and cabinet (open front); randomised
  dimensions and two families (``train``, ``heldout``).
* **Objects** (:mod:`~parl.envs.kitchen.objects`): bowl, mug, pan, medicine-bottle,
  water-bottle, food in red, green, blue, yellow, grey, brown; three shape variants per category
  (variant 2 held out); up to 4 per scene.
* **Abstract actions**: ``(pick <colour> <type> <location>)`` and ``(place ...)``, the 360
  actions of :data:`SCHEMA`, executed by a floating gripper whose feasibility is decided in
  simulation (:mod:`~parl.envs.kitchen.world`).
* **Observation** (:mod:`~parl.envs.kitchen.observation`): ``points`` float32 (11, 512, 6) —
  slots 0-4 the locations in schema order, 5-10 the objects — xyz (m, world) + rgb in [0, 1],
  from six segmented RGB-D cameras, and ``object_mask`` (11,).
* :func:`shortest_plan` is the symbolic planner over the true scene.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from parl.envs.kitchen.all_objects import AllObjectsEnv
from parl.envs.kitchen.base import MAX_STEPS, KitchenEnv, describe
from parl.envs.kitchen.layout import FAMILIES, LOCATIONS, KitchenLayout, Region
from parl.envs.kitchen.objects import CATEGORIES, COLOUR_NAMES, ObjectSpec, sample_spec
from parl.envs.kitchen.observation import NUM_POINTS, NUM_SLOTS, OBS_SHAPE, CameraConfig, observe
from parl.envs.kitchen.planner import shortest_plan
from parl.envs.kitchen.scene import SETTINGS, Scene, SceneOptions, sample_scene, split_options
from parl.envs.kitchen.sink import SinkEnv
from parl.envs.kitchen.world import SCHEMA, KitchenWorld, Outcome
from parl.errors import InputError

ENV_CLASSES: dict[str, type[KitchenEnv]] = {"all-objects": AllObjectsEnv, "sink": SinkEnv}
ENV_IDS = {"all-objects": "parl/Kitchen-AllObjects-v0", "sink": "parl/Kitchen-Sink-v0"}


def register() -> None:
    """Register the two envs with gymnasium (idempotent; done on import)."""
    for setting, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            cls = ENV_CLASSES[setting]
            gym.register(id=env_id, entry_point=f"{cls.__module__}:{cls.__name__}")


def make(setting: str, **options: Any) -> KitchenEnv:
    """The unwrapped env of a setting (``"all-objects"`` or ``"sink"``)."""
    if setting not in ENV_CLASSES:
        raise InputError(f"unknown kitchen setting {setting!r}; known: {', '.join(SETTINGS)}")
    return ENV_CLASSES[setting](**options)


register()

__all__ = [
    "CATEGORIES",
    "COLOUR_NAMES",
    "FAMILIES",
    "LOCATIONS",
    "MAX_STEPS",
    "NUM_POINTS",
    "NUM_SLOTS",
    "OBS_SHAPE",
    "SCHEMA",
    "SETTINGS",
    "AllObjectsEnv",
    "CameraConfig",
    "KitchenEnv",
    "KitchenLayout",
    "KitchenWorld",
    "ObjectSpec",
    "Outcome",
    "Region",
    "Scene",
    "SceneOptions",
    "SinkEnv",
    "describe",
    "make",
    "observe",
    "register",
    "sample_scene",
    "sample_spec",
    "shortest_plan",
    "split_options",
]
