"""Gymnasium envs of the baselines: what an A2C agent trains in and every baseline is tested in.

* :class:`EndToEndEnv`: observation ``{"image": 7x7x3 egocentric view, "mission": tokens}``,
  the 7 primitive actions of minigrid (``Discrete(7)``).
* :class:`HighLevelEnv`: observation ``{"grid": 13x13x5 full observation, "mission": tokens}``,
  an abstract action of :data:`parl.envs.babyai.SCHEMA` (``Discrete(24)``); one step executes it
  with the oracle controller (:func:`parl.envs.babyai.execute`), which does nothing where the
  action cannot be executed.

Reward (both, the paper's): sparse, only when the mission is done, scaled by the low-level steps
taken, ``1 - 0.9 * steps / 200`` (minigrid's ``_reward``). An episode terminates when the mission
is done and is truncated at 200 low-level steps or (high level) at 40 abstract actions. Values are
float32 (SB3 would treat a uint8 image as pixels, rescale and transpose it).

Tasks: without ``options={"task_seed": s}``, each reset draws the next task seed from a stream
seeded by ``reset(seed=...)`` (SB3 seeds env ``i`` with ``seed + i``), below the test seeds; with
it, the task of seed ``s`` (evaluation: ``parl.eval.tasks.task_seeds``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from parl.baselines.samples import MISSION_TOKENS, MISSION_WORDS, VIEW_SHAPE, egocentric_view
from parl.baselines.samples import mission_tokens as tokens_of
from parl.errors import InputError
from parl.eval.tasks import TEST_SEED, eval_setting
from parl.planning.closed_loop import MAX_ABSTRACT_ACTIONS

#: Low-level steps of an episode (the PARL envs' ``max_steps``, minigrid's reward scale).
MAX_STEPS = 200

#: The two kinds of baseline: what the agent observes and acts with.
KINDS = ("end-to-end", "high-level")


def scaled_reward(steps: int, max_steps: int = MAX_STEPS) -> float:
    """The reward for a mission done after ``steps`` low-level steps: ``1 - 0.9 * steps / max``."""
    return 1.0 - 0.9 * steps / max_steps


def mission_done(u: Any) -> bool:
    """Whether the unwrapped env ``u`` carries the mission's target (the closed loop's test)."""
    return u.carrying is not None and u.carrying in u.instrs.desc.obj_set


def _mission_space() -> spaces.Box:
    return spaces.Box(0, len(MISSION_WORDS) - 1, (MISSION_TOKENS,), np.float32)


class BaselineEnv(gym.Env):
    """What both envs share: the task stream, the mission tokens, the step limit, the reward."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, env: Any, max_steps: int = MAX_STEPS) -> None:
        super().__init__()
        self.env = env
        self.u = env.unwrapped
        if self.u.max_steps != max_steps:
            raise InputError(
                f"the env runs {self.u.max_steps} steps; the baselines need {max_steps}"
            )
        self.max_steps = max_steps
        self._stream = np.random.default_rng([0, 0xA2C])
        self._tokens = np.zeros(MISSION_TOKENS, np.float32)
        self.task_seed = -1

    def _obs(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._stream = np.random.default_rng([int(seed), 0xA2C])
        if options and "task_seed" in options:
            self.task_seed = int(options["task_seed"])
        else:
            self.task_seed = int(self._stream.integers(0, TEST_SEED))
        _, info = self.env.reset(seed=self.task_seed)
        self._tokens = tokens_of(self.u.mission).astype(np.float32)
        return self._obs(), {**info, "task_seed": self.task_seed}

    def _outcome(self) -> tuple[float, bool, bool, dict[str, Any]]:
        """Reward, terminated, truncated and info after a step."""
        steps = int(self.u.step_count)
        success = mission_done(self.u)
        truncated = not success and steps >= self.max_steps
        info = {"success": success, "low_steps": steps, "mission": self.u.mission}
        return (scaled_reward(steps, self.max_steps) if success else 0.0), success, truncated, info


class EndToEndEnv(BaselineEnv):
    """End-to-End: the egocentric view and the instruction -> one of minigrid's 7 actions."""

    def __init__(self, env: Any, max_steps: int = MAX_STEPS) -> None:
        super().__init__(env, max_steps)
        self.observation_space = spaces.Dict(
            {"image": spaces.Box(0, 255, VIEW_SHAPE, np.float32), "mission": _mission_space()}
        )
        self.action_space = spaces.Discrete(7)

    def _obs(self) -> dict[str, np.ndarray]:
        return {"image": egocentric_view(self.u).astype(np.float32), "mission": self._tokens}

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        self.env.step(int(action))
        reward, terminated, truncated, info = self._outcome()
        return self._obs(), reward, terminated, truncated, info


class HighLevelEnv(BaselineEnv):
    """High-Level: the full observation and the instruction -> an abstract action, executed by the
    oracle controller; also truncated after ``max_actions`` abstract actions."""

    def __init__(
        self, env: Any, max_steps: int = MAX_STEPS, max_actions: int = MAX_ABSTRACT_ACTIONS
    ) -> None:
        from parl.envs.babyai import OBS_SHAPE, SCHEMA

        super().__init__(env, max_steps)
        self.actions = SCHEMA.actions
        self.max_actions = max_actions
        self.taken = 0
        self.observation_space = spaces.Dict(
            {"grid": spaces.Box(0, 255, OBS_SHAPE, np.float32), "mission": _mission_space()}
        )
        self.action_space = spaces.Discrete(len(self.actions))

    def _obs(self) -> dict[str, np.ndarray]:
        return {"grid": self.u.last_obs.astype(np.float32), "mission": self._tokens}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        self.taken = 0
        return super().reset(seed=seed, options=options)

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        from parl.envs.babyai import execute

        chosen = self.actions[int(action)]
        result = execute(self.env, chosen)
        self.taken += 1
        reward, terminated, truncated, info = self._outcome()
        truncated = (
            truncated or result.truncated or (not terminated and self.taken >= self.max_actions)
        )
        info.update(
            action=str(chosen),
            feasible=result.success,
            reason=result.reason,
            action_steps=result.steps,
            cut_off=result.truncated,
        )
        return self._obs(), reward, terminated, truncated, info


ENV_KINDS: dict[str, type[BaselineEnv]] = {"end-to-end": EndToEndEnv, "high-level": HighLevelEnv}


def check_kind(kind: str) -> str:
    if kind not in ENV_KINDS:
        raise InputError(f"unknown baseline kind {kind!r}; known: {', '.join(KINDS)}")
    return kind


def training_env(kind: str, column: str) -> BaselineEnv:
    """A ``kind`` env on the training split of the Table 1 column ``column`` (the options the
    training datasets were collected with: ``split_options(split, "train")``)."""
    from parl.envs.babyai import make, split_options

    spec = eval_setting(column)
    return ENV_KINDS[check_kind(kind)](make(spec.setting, **split_options(spec.split, "train")))


def evaluation_env(kind: str, column: str) -> BaselineEnv:
    """A ``kind`` env on the test tasks of the Table 1 column ``column``."""
    return ENV_KINDS[check_kind(kind)](eval_setting(column).make_env())
