"""The gymnasium base of the two kitchen settings.

* **Observation**: ``{"points": float32 (11, 512, 6), "object_mask": int8 (11,)}`` in the
  layout of :mod:`parl.envs.kitchen.observation`.
* **Actions**: ``Discrete(360)``, the index of an abstract action in :data:`SCHEMA` order,
  executed by the floating-gripper primitive (:mod:`parl.envs.kitchen.world`). An action on an
  object absent from the scene is infeasible (``info["reason"]`` says why), not an error.
  :meth:`KitchenEnv.step_selected` executes an action on the slot a low-level selector chose.
* **Reward**: 1 when an action matching the goal succeeds, else 0.
* **Termination**: that success; truncation after ``max_steps`` abstract actions (5, as the
  paper's evaluation).

``reset`` draws scenes until the setting's task (:meth:`KitchenEnv._task`) accepts one; its
``info`` holds the mission, the goal and the planner's shortest plan. ``render()`` (render mode
``"rgb_array"``) returns a picture from a front camera; :meth:`KitchenEnv.camera_images` the six
cameras' RGB-D and segmentation images.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from parl.actions import AbstractAction
from parl.envs.kitchen.cameras import Camera, Image, body_ids, default_cameras, render
from parl.envs.kitchen.observation import (
    NUM_SLOTS,
    OBS_SHAPE,
    CameraConfig,
    Observation,
    observe,
    slot_bodies,
)
from parl.envs.kitchen.scene import Scene, SceneOptions, sample_scene
from parl.envs.kitchen.world import SCHEMA, KitchenWorld, Outcome
from parl.errors import InputError, ParlError

MAX_STEPS = 5
MAX_TRIES = 200
BOUND = 5.0  # |coordinate| bound of the observation space (the kitchen spans about 2 m)
PREPOSITION = {"sink": "in", "cabinet": "in"}
OUTLINE = (255, 0, 255)  # the colour that marks the acted-on body in pictures


def describe(action: AbstractAction) -> str:
    """An instruction for one action: "place the red bowl in the sink", "pick up ... from"."""
    obj = " ".join(w for w in action._display[0]).replace("-", " ")
    loc = next(iter(action.args[1])).replace("-", " ")
    if action.verb == "pick":
        return f"pick up the {obj} from the {loc}"
    prep = PREPOSITION.get(next(iter(action.args[1])), "on")
    return f"place the {obj} {prep} the {loc}"


class KitchenEnv(gym.Env):
    """A kitchen setting; subclasses define :attr:`setting` and :meth:`_task`."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 2}
    setting: ClassVar[str] = ""

    def __init__(
        self,
        family: str = "train",
        variants: tuple[int, ...] | list[int] = (0, 1),
        withhold: tuple[str, ...] | list[str] = (),
        require: tuple[str, ...] | list[str] = (),
        min_objects: int = 2,
        max_objects: int = 4,
        width: int = 320,
        height: int = 240,
        sampling: str = "random",
        max_steps: int = MAX_STEPS,
        render_mode: str | None = None,
        decor: bool = False,
    ) -> None:
        self.options = SceneOptions(
            self.setting,
            family,
            tuple(variants),
            tuple(withhold),
            tuple(require),
            min_objects,
            max_objects,
        )
        self.camera = CameraConfig(width, height, sampling)
        self.max_steps = max_steps
        self.render_mode = render_mode
        self.world = KitchenWorld(decor=decor)
        self.observation_space = spaces.Dict(
            {
                "points": spaces.Box(-BOUND, BOUND, OBS_SHAPE, np.float32),
                "object_mask": spaces.MultiBinary(NUM_SLOTS),
            }
        )
        self.action_space = spaces.Discrete(len(SCHEMA.actions))
        self.goal: AbstractAction | None = None
        self.mission = ""
        self.plan: list[AbstractAction] = []
        self.steps = 0
        self.scene_seed = 0
        self.last: Observation | None = None

    # ----- the setting's task ----------------------------------------------------------------
    def _task(self, rng: np.random.Generator) -> tuple[AbstractAction, list[AbstractAction]] | None:
        """A goal and its shortest plan in the built scene, or None to draw another scene."""
        raise NotImplementedError

    def _scene(self, rng: np.random.Generator) -> Scene:
        return sample_scene(rng, self.options)

    # ----- gymnasium -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        for _ in range(MAX_TRIES):
            self.scene_seed = int(self.np_random.integers(0, 2**31 - 1))
            rng = np.random.default_rng(self.scene_seed)
            scene = self._scene(rng)
            self.world.build(scene.layout, scene.specs, scene.locations, self.scene_seed, rng)
            if not self.world.specs:
                continue
            task = self._task(rng)
            if task is not None:
                break
        else:
            raise ParlError(f"no {self.setting} task found in {MAX_TRIES} scenes")
        self.goal, self.plan = task
        self.mission = describe(self.goal)
        self.steps = 0
        return self._observe(), self._info()

    def step(self, action: int):
        return self.step_selected(action, None)

    def step_selected(self, action: int, slot: int | None):
        """:meth:`step` with the low-level choice made by a selector: the abstract action's verb
        applied to observation slot ``slot`` (the object to pick, or the location to put the
        held one), whatever the action's words name; ``None`` grounds the words in the true
        scene (the oracle selector). ``info["executed"]`` is the action that was attempted."""
        if not 0 <= int(action) < len(SCHEMA.actions):
            raise InputError(f"action {action} is outside Discrete({len(SCHEMA.actions)})")
        if self.goal is None:
            raise InputError("call reset() before step()")
        a = SCHEMA.actions[int(action)]
        if slot is not None and not 0 <= int(slot) < NUM_SLOTS:
            raise InputError(f"slot {slot} is outside 0..{NUM_SLOTS - 1}")
        done_by = a if slot is None else self.world.grounded(a.verb, int(slot))
        if done_by is None:
            out = Outcome(False, f"slot {slot} holds nothing to {a.verb}")
        else:
            out = self.world.execute(done_by, self.steps)
        self.steps += 1
        done = out.success and done_by is not None and self.goal.matches(done_by)
        info = {**self._info(), "action": str(a), "feasible": out.success, "reason": out.reason}
        info["executed"] = "" if done_by is None else str(done_by)
        truncated = not done and self.steps >= self.max_steps
        return self._observe(), float(done), done, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.picture()

    def close(self) -> None:
        self.world.close()

    # ----- helpers ---------------------------------------------------------------------------
    def picture(self, width: int = 640, height: int = 480, slot: int | None = None) -> np.ndarray:
        """An RGB picture of the scene (uint8 [height, width, 3]) from the front; with ``slot``,
        the body of that observation slot is outlined (the object or location acted on)."""
        lay = self.world.layout
        assert lay is not None
        cam = Camera("picture", (0.0, -lay.depth - 1.3, lay.height + 1.3),
                     (0.0, -lay.depth / 2, lay.height + 0.15), 55.0)  # fmt: skip
        img = render(self.world.client, cam, width, height)
        rgb = img.rgb.copy()
        body = slot_bodies(self.world)[slot] if slot is not None else -1
        rows, cols = np.nonzero(body_ids(img.seg) == body) if body >= 0 else ((), ())
        if len(rows):
            r0, r1 = max(rows.min() - 3, 0), min(rows.max() + 3, height - 1)
            c0, c1 = max(cols.min() - 3, 0), min(cols.max() + 3, width - 1)
            for t in range(2):  # a 2-pixel magenta frame
                rgb[[r0 + t, r1 - t], c0 : c1 + 1] = OUTLINE
                rgb[r0 : r1 + 1, [c0 + t, c1 - t]] = OUTLINE
        return rgb

    def camera_images(self) -> dict[str, Image]:
        """The six cameras' current RGB-D + segmentation images (the observation's source)."""
        obs = observe(self.world, self.camera, np.random.default_rng(0), keep_images=True)
        assert obs.images is not None and self.world.layout is not None
        names = [c.name for c in default_cameras(self.world.layout)]
        return dict(zip(names, obs.images, strict=True))

    def _observe(self) -> dict[str, np.ndarray]:
        rng = np.random.default_rng([self.scene_seed, 0x0B5, self.steps])
        self.last = observe(self.world, self.camera, rng)
        return {"points": self.last.points, "object_mask": self.last.object_mask.astype(np.int8)}

    def _info(self) -> dict[str, Any]:
        return {
            "mission": self.mission,
            "goal": str(self.goal),
            "plan": [str(a) for a in self.plan],
            "objects": [s.name for s in self.world.specs],
            "locations": self.world.locations(),
            "held": None if self.world.held is None else self.world.specs[self.world.held].name,
            "steps": self.steps,
        }
