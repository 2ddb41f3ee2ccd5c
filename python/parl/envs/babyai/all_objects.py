"""All-Objects: pick up the <colour> <key|ball|box>, behind up to three recursively locked doors.

* **Mission**: "pick up the <colour> <type>"; the abstract goal ``(pick-up <colour> <type>)``.
* **Scene**: as Key-Door (:mod:`parl.envs.babyai.key_door`): 3x3 rooms of size 5, a nested chain
  of 3 locked rooms, 3 keys for the 3 locked doors and 3 distractor objects, plus **1 target
  object** of any type (key, ball or box), 7 objects in all, colour/type pairs unique.
* **Target**: placed at depth ``d`` (a free room for ``d = 0``, else inside L_d), ``d`` drawn
  uniformly from the depths the options allow; the shortest plan has ``2d + 1`` abstract actions.
* **Observation**: :data:`parl.envs.babyai.OBS_SHAPE` float32. **Actions**: ``Discrete(7)``.
* **Reward**: ``1 - 0.9 * steps / 200`` on picking up the target, else 0.
* **Termination**: picking up the target; truncation after 200 low-level steps.

Choices where the appendix is silent: as Key-Door (open doors between free rooms, nested locks,
unique colour/type pairs); the target's type is uniform over the allowed types, and a target key
never has a lock colour (the lock keys already use those colours).
"""

from __future__ import annotations

from minigrid.core.constants import COLOR_NAMES

from parl.envs.babyai.base import BabyAIEnv, Reject, Task
from parl.envs.babyai.chain import build_chain, roles, sample_lock_colours
from parl.envs.babyai.options import OBJECT_TYPES


class AllObjectsEnv(BabyAIEnv):
    """``parl/BabyAI-AllObjects-v0``."""

    setting = "all-objects"

    def _generate(self) -> Task:
        o = self.options
        depth = self._rand_elem(o.depths)
        if o.require:
            colour, kind = self._rand_elem(o.require)
        else:
            kind = self._rand_elem(OBJECT_TYPES)
            colour = self._rand_elem(COLOR_NAMES)
        if not o.allowed(colour, kind):
            raise Reject("withheld target")
        colours = sample_lock_colours(self, avoid=(colour,) if kind == "key" else ())
        locks, keys, by_depth = build_chain(self, colours)
        target = self.place(self.make_object(colour, kind), self._rand_elem(by_depth[depth]))
        used = {(k.color, "key") for k in keys} | {(colour, kind)}
        rooms = [r for rs in by_depth for r in rs]
        distractors = [
            self.place(self.make_object(c, t), self._rand_elem(rooms))
            for c, t in self.sample_distractors(3, used, OBJECT_TYPES)
        ]
        return Task(target, depth, locks, keys, distractors, roles(by_depth))
