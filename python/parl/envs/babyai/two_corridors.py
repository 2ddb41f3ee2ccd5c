"""Two-Corridors: pick up the <colour> key at the end of one of two disconnected corridors.

* **Mission**: "pick up the <colour> key"; the abstract goal ``(pick-up <colour> key)``.
* **Scene**: 3x3 rooms of size 5, a random door position on every internal wall. The middle row
  (or, at random, the middle column) is a free *hall* of 3 rooms joined by open doors; the two
  outer rows (columns) are corridors A and B of 3 rooms each, entered from the hall at either end
  (drawn per corridor) and traversed through **3 locked doors each** (6 locked doors, all 6
  colours). The corridors touch only the hall, through their entrance door: they are disconnected
  from each other. **6 keys** and **3 distractors** (balls or boxes): A's keys kA1 (in the hall),
  kA2 (in A1), kA3 (in A2); B's keys kB2 (in B1), kB3 (in B2); and kB1, the key of B's entrance,
  lies at the end of A (in A3). The agent starts in the hall.
* **Target**: by default kB1, the key at the end of corridor A (7 abstract actions: through A, and
  B is an unopenable decoy). With ``max_plan_length`` below 7 (the longer-steps training split)
  the target is the key at depth ``d`` of corridor A (kA1, kA2, kA3), ``2d + 1`` actions.
* **Observation**: :data:`parl.envs.babyai.OBS_SHAPE` float32. **Actions**: ``Discrete(7)``.
* **Reward**: ``1 - 0.9 * steps / 200`` on picking up the target, else 0.
* **Termination**: picking up the target; truncation after 200 low-level steps.

Choices where the appendix is ambiguous: "6 keys" for 6 locked doors use all 6 colours, so there is
no seventh colour for a separate target key; the target is therefore one of the 6 keys (B's first
key, placed at the end of A), which keeps every colour/type pair unique and the mission
unambiguous ("the", not "a", key). The hall doors are open (they must share colours with the locked
doors, and open doors keep ``(open c door)`` naming the locked one). Distractors are balls and
boxes, since a seventh key would repeat a colour. For the same reason this setting cannot withhold
any key or door colour (e.g. the novel-combination split's ``red key``): asking raises
:class:`parl.InputError`.
"""

from __future__ import annotations

from minigrid.core.world_object import Key

from parl.envs.babyai.base import BabyAIEnv, Reject, Room, Task
from parl.envs.babyai.options import COLOR_NAMES


class TwoCorridorsEnv(BabyAIEnv):
    """``parl/BabyAI-TwoCorridors-v0``."""

    setting = "two-corridors"

    def _generate(self) -> Task:
        o = self.options
        depth = self._rand_elem(o.depths)
        vertical = self._rand_bool()

        def room(col: int, row: int) -> Room:
            return (row, col) if vertical else (col, row)

        side_a = self._rand_elem([0, 2])
        corridors, entrances = [], []
        for side in (side_a, 2 - side_a):
            end = self._rand_elem([0, 2])
            corridors.append([room(end, side), room(1, side), room(2 - end, side)])
            entrances.append(room(end, 1))
        hall = [room(c, 1) for c in range(3)]
        colours = [COLOR_NAMES[int(i)] for i in self.np_random.permutation(6)]
        # colours[0:3] lock A1..A3, colours[3:6] lock B1..B3; the target's colour by depth:
        target_colour = colours[depth] if depth < 3 else colours[3]
        if o.require and (target_colour, "key") not in o.require:
            raise Reject("target colour not required")
        self.connect_rooms(hall)
        locks = []
        for rooms, entrance, cs in zip(
            corridors, entrances, (colours[:3], colours[3:]), strict=True
        ):
            locks.append(self.lock(entrance, rooms[0], cs[0]))
            locks.append(self.lock(rooms[0], rooms[1], cs[1]))
            locks.append(self.lock(rooms[1], rooms[2], cs[2]))
        self.place_agent_in(hall)
        (a1, a2, a3), (b1, b2, _) = corridors
        where = [self._rand_elem(hall), a1, a2, a3, b1, b2]  # kA1 kA2 kA3 kB1 kB2 kB3
        keys = [self.place(Key(c), r) for c, r in zip(colours, where, strict=True)]
        target = keys[depth]
        used = {(c, "key") for c in colours}
        rooms = [r for rs in (hall, *corridors) for r in rs]
        distractors = [
            self.place(self.make_object(c, t), self._rand_elem(rooms))
            for c, t in self.sample_distractors(3, used, ("ball", "box"))
        ]
        role = {r: "hall" for r in hall}
        for name, rs in zip("AB", corridors, strict=True):
            role.update({r: f"{name}{k + 1}" for k, r in enumerate(rs)})
        return Task(target, depth, locks, keys, distractors, role)
