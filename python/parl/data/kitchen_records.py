"""A kitchen trajectory: a :class:`~parl.data.records.Trajectory` of point-cloud states.

``states`` is float16 ``[n + 1, 11, 512, 6]`` (the layout of
:mod:`parl.envs.kitchen.observation`) and ``object_mask`` bool ``[n + 1, 11]``. There is no
low level (the floating gripper's primitive is not learned): ``low_observations`` is empty,
``low_actions`` empty and ``segments`` all zeros. ``labels`` bool ``[n + 1, 360]`` is the
simulated feasibility of every schema action in each state (dense supervision beyond the
executed actions). ``index`` is the scene index (a scene gives several trajectories) and ``seed``
the scene's seed. Needs no PyBullet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from parl.data.records import Trajectory

DOMAIN = "kitchen"


@dataclass
class KitchenTrajectory(Trajectory):
    """A trajectory whose states are slot point clouds, with their object mask."""

    object_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 11), bool))
    labels: np.ndarray = field(default_factory=lambda: np.zeros((0, 360), bool))

    def __post_init__(self) -> None:
        super().__post_init__()
        assert self.object_mask.shape == self.states.shape[:2], "one mask row per state"
        assert len(self.labels) == len(self.states), "one label row per state"


def no_low_level(states: np.ndarray) -> dict[str, np.ndarray]:
    """The empty low-level fields of a trajectory with these states."""
    return {
        "low_observations": np.zeros((0, *states.shape[1:]), states.dtype),
        "low_actions": np.zeros(0, np.int8),
        "segments": np.zeros(len(states), np.int64),
    }
