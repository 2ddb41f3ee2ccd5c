"""One demonstration trajectory, segmented by abstract action."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parl.actions import AbstractAction


@dataclass
class Trajectory:
    """A demonstration: instruction, abstract actions, states and low-level segments.

    ``states[0]`` is the initial observation and ``states[i + 1]`` the one after ``actions[i]``
    (uint8, the BabyAI observation layout). ``feasible[i]`` is what the environment did with
    ``actions[i]`` (True: it succeeded). Segment ``i`` of the low level is
    ``low_observations[segments[i]:segments[i + 1]]`` (the observation before each low-level
    action) with ``low_actions`` over the same range. ``failure`` marks a trajectory that ends with
    an action chosen as infeasible; ``success`` that the mission was accomplished.
    """

    index: int
    seed: int
    instruction: str
    goal: AbstractAction
    plan_length: int
    actions: list[AbstractAction]
    feasible: list[bool]
    states: np.ndarray
    low_observations: np.ndarray
    low_actions: np.ndarray
    segments: np.ndarray
    success: bool
    failure: bool

    def __post_init__(self) -> None:
        n = len(self.actions)
        assert len(self.feasible) == n and len(self.states) == n + 1 and len(self.segments) == n + 1
        assert len(self.low_observations) == len(self.low_actions) == int(self.segments[-1])

    @property
    def num_steps(self) -> int:
        return int(len(self.low_actions))

    def segment(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Low-level observations and actions of abstract action ``i``."""
        a, b = int(self.segments[i]), int(self.segments[i + 1])
        return self.low_observations[a:b], self.low_actions[a:b]
