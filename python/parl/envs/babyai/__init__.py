"""BabyAI task settings of PARL on minigrid: Key-Door, All-Objects, Two-Corridors.

Importing this package registers ``parl/BabyAI-KeyDoor-v0``, ``parl/BabyAI-AllObjects-v0`` and
``parl/BabyAI-TwoCorridors-v0`` with gymnasium (keyword options: ``min_plan_length``,
``max_plan_length``, ``withhold``, ``require``; see :class:`TaskOptions`).

**Observation layout** (every env, dataset and model uses it): one array of shape
:data:`OBS_SHAPE` = ``(13, 13, 5)``, indexed ``[x, y, channel]``, float32 from the envs and uint8 in
datasets (the same integer values):

* 0: object type index (minigrid ``OBJECT_TO_IDX``: 1 empty, 2 wall, 4 door, 5 key, 6 ball,
  7 box, 10 agent),
* 1: colour index (``COLOR_TO_IDX``: red 0, green 1, blue 2, purple 3, yellow 4, grey 5; walls
  are grey, empty cells 0),
* 2: state (door: 0 open, 1 closed, 2 locked; the agent's cell: its direction, 0 = +x, 1 = +y,
  2 = -x, 3 = -y),
* 3, 4: the carried object's type index and colour index, broadcast to every cell (0 and 0 when
  nothing is carried).

Channels 0-2 equal minigrid's ``FullyObsWrapper`` image (agent cell ``(10, 0, dir)``); 3-4 add
the carried object, which that image does not show.

**Abstract actions**: ``(pick-up <colour> <key|ball|box>)`` and ``(open <colour> door)``, the 24
actions of :data:`SCHEMA`. :func:`shortest_plan` is the symbolic planner, :func:`execute` the oracle
controller.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from parl.envs.babyai.all_objects import AllObjectsEnv
from parl.envs.babyai.base import MAX_STEPS, BabyAIEnv, Task
from parl.envs.babyai.controller import Execution, achieved, execute, snapshot
from parl.envs.babyai.key_door import KeyDoorEnv
from parl.envs.babyai.observation import OBS_SHAPE, observe
from parl.envs.babyai.options import SETTINGS, SPLITS, TaskOptions, split_options
from parl.envs.babyai.planner import describe, goal_action, shortest_plan
from parl.envs.babyai.two_corridors import TwoCorridorsEnv
from parl.errors import InputError
from parl.language.domains import BABYAI_COLORS, babyai_schema

COLOURS = list(BABYAI_COLORS)

#: The BabyAI action schema: 18 pick-up actions then 6 open actions.
SCHEMA = babyai_schema()

ENV_CLASSES: dict[str, type[BabyAIEnv]] = {
    "key-door": KeyDoorEnv,
    "all-objects": AllObjectsEnv,
    "two-corridors": TwoCorridorsEnv,
}
ENV_IDS = {
    "key-door": "parl/BabyAI-KeyDoor-v0",
    "all-objects": "parl/BabyAI-AllObjects-v0",
    "two-corridors": "parl/BabyAI-TwoCorridors-v0",
}


def register() -> None:
    """Register the three envs with gymnasium (idempotent; done on import)."""
    for setting, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            cls = ENV_CLASSES[setting]
            gym.register(
                id=env_id,
                entry_point=f"{cls.__module__}:{cls.__name__}",
                max_episode_steps=None,
            )


def make(setting: str, **options: Any) -> BabyAIEnv:
    """The unwrapped env of a setting (``"key-door"``, ...), with :class:`TaskOptions` keywords."""
    if setting not in ENV_CLASSES:
        raise InputError(f"unknown BabyAI setting {setting!r}; known: {', '.join(SETTINGS)}")
    return ENV_CLASSES[setting](**options)


register()

__all__ = [
    "MAX_STEPS",
    "OBS_SHAPE",
    "SCHEMA",
    "SETTINGS",
    "SPLITS",
    "AllObjectsEnv",
    "BabyAIEnv",
    "Execution",
    "KeyDoorEnv",
    "Task",
    "TaskOptions",
    "TwoCorridorsEnv",
    "achieved",
    "describe",
    "execute",
    "goal_action",
    "make",
    "observe",
    "register",
    "shortest_plan",
    "snapshot",
    "split_options",
]
