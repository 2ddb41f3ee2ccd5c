"""Key-Door: pick up the <colour> key, which lies behind up to three recursively locked doors.

* **Mission**: "pick up the <colour> key" (``PickupInstr``); the abstract goal
  ``(pick-up <colour> key)``.
* **Scene**: 3x3 rooms of size 5 (13x13 grid), a random door position on every internal wall. A
  chain L1-L2-L3 of locked rooms (see :mod:`parl.envs.babyai.chain`), 3 keys for the 3 locked doors
  (L1's in a free room, L2's in L1, L3's in L2) and 3 distractor objects (key, ball or box of a
  unique colour/type, in any room). The agent starts in a free room, facing a random direction.
* **Target**: the key at depth ``d`` drawn uniformly from the depths the options allow: for
  ``d < 3`` the key of L_{d+1}, for ``d = 3`` one of the three distractors is a key placed in L3.
  The shortest plan has ``2d + 1`` abstract actions (1, 3, 5, 7).
* **Observation**: :data:`parl.envs.babyai.OBS_SHAPE` float32 (full grid + carried object).
* **Actions**: minigrid's 7 low-level actions (``Discrete(7)``).
* **Reward**: ``1 - 0.9 * steps / 200`` on picking up the target, else 0.
* **Termination**: picking up the target; truncation after 200 low-level steps.

Choices where the appendix is silent: the doors joining free rooms are *open* doors (closed ones add
about 8 steps, make the bot's navigation non-shortest, and would make ``(open c door)`` ambiguous
with the locked doors); locked rooms are nested (the notes' non-nested variant comes within 15
steps of the 200-step budget); colour/type pairs are unique in a scene, so every abstract action
names one object.
"""

from __future__ import annotations

from minigrid.core.constants import COLOR_NAMES
from minigrid.core.world_object import Key

from parl.envs.babyai.base import BabyAIEnv, Reject, Task
from parl.envs.babyai.chain import build_chain, roles, sample_lock_colours


class KeyDoorEnv(BabyAIEnv):
    """``parl/BabyAI-KeyDoor-v0``."""

    setting = "key-door"

    def _generate(self) -> Task:
        o = self.options
        depth = self._rand_elem(o.depths)
        want = [c for c, _ in o.require]
        fixed: dict[int, str] = {}
        if want and depth < 3:
            fixed[depth] = self._rand_elem(want)
            if fixed[depth] not in o.lock_colours():
                raise Reject("required key colour cannot lock a door")
        # a required target in L3 is a spare key: keep its colour off the locks
        avoid = (self._rand_elem(want),) if want and depth == 3 else ()
        colours = sample_lock_colours(self, fixed, avoid)
        locks, keys, by_depth = build_chain(self, colours)
        distractors = []
        if depth < 3:
            target = keys[depth]
        else:
            spare = [c for c in COLOR_NAMES if c not in colours and o.allowed(c, "key")]
            if avoid:
                spare = [c for c in spare if c in avoid]
            if not spare:
                raise Reject("no colour left for a target key in L3")
            target = self.place(Key(self._rand_elem(spare)), by_depth[3][0])
            distractors.append(target)
        used = {(k.color, "key") for k in keys} | {(target.color, "key")}
        rooms = [r for rs in by_depth for r in rs]
        for colour, kind in self.sample_distractors(
            3 - len(distractors), used, ("key", "ball", "box")
        ):
            distractors.append(self.place(self.make_object(colour, kind), self._rand_elem(rooms)))
        return Task(target, depth, locks, keys, distractors, roles(by_depth))
