"""The base environment of the three settings: 3x3 rooms of size 5 (a 13x13 grid), 200 steps.

Subclasses implement :meth:`BabyAIEnv._generate`, which builds doors and objects on the fresh room
grid (random door position on every internal wall, drawn by minigrid's ``RoomGrid``) and returns a
:class:`Task`. Generation is rejection-sampled quietly; a layout is kept only when every object and
door is reachable with locked doors treated as open (nothing blocks), and the symbolic planner's
shortest plan has exactly ``2 * depth + 1`` actions.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from minigrid.core.constants import COLOR_NAMES
from minigrid.core.roomgrid import RoomGrid
from minigrid.core.world_object import Ball, Box, Door, Key, WorldObj
from minigrid.envs.babyai.core.roomgrid_level import RoomGridLevel
from minigrid.envs.babyai.core.verifier import ObjDesc, PickupInstr

from parl.envs.babyai.navigation import flood, neighbours, touches
from parl.envs.babyai.observation import OBS_SHAPE, observe
from parl.envs.babyai.options import Combo, TaskOptions
from parl.errors import ParlError

ROOM_SIZE = 5
MAX_STEPS = 200
MAX_TRIES = 1000
Room = tuple[int, int]  # (column i, row j)
OBJECT_CLASSES = {"key": Key, "ball": Ball, "box": Box}


class Reject(Exception):
    """A sampled layout that cannot be used; generation draws another."""


@dataclass
class Task:
    """What the generator built: the target, its depth and the locked doors, for tests and tools."""

    target: WorldObj
    depth: int
    locks: list[Door]  # every locked door (chain order; Two-Corridors: corridor A then B)
    keys: list[Key]  # the keys of the locked doors (same order as locks)
    distractors: list[WorldObj]
    roles: dict[Room, str] = field(default_factory=dict)  # room -> "free", "L1", "A2", "hall", ...

    @property
    def plan_length(self) -> int:
        return 2 * self.depth + 1


def _adjacent(a: Room, b: Room) -> bool:
    return abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1


def _connected(rooms: set[Room]) -> bool:
    if not rooms:
        return True
    start = next(iter(rooms))
    seen, todo = {start}, [start]
    while todo:
        r = todo.pop()
        for n in rooms:
            if n not in seen and _adjacent(r, n):
                seen.add(n)
                todo.append(n)
    return seen == rooms


def _chain_topologies() -> list[tuple[Room, Room, Room]]:
    """Every (L1, L2, L3) path of rooms whose other 6 rooms are connected and touch L1."""
    rooms = [(i, j) for j in range(3) for i in range(3)]
    out = []
    for a, b, c in itertools.permutations(rooms, 3):
        if not (_adjacent(a, b) and _adjacent(b, c)):
            continue
        free = set(rooms) - {a, b, c}
        if _connected(free) and any(_adjacent(a, f) for f in free):
            out.append((a, b, c))
    return out


CHAIN_TOPOLOGIES = _chain_topologies()


class BabyAIEnv(RoomGridLevel):
    """A PARL BabyAI task; the observation is :func:`observe`'s layout as ``float32``."""

    setting: ClassVar[str] = ""

    def __init__(
        self,
        min_plan_length: int | None = None,
        max_plan_length: int | None = None,
        withhold: tuple[str, ...] | list[str] = (),
        require: tuple[str, ...] | list[str] = (),
        max_steps: int = MAX_STEPS,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        self.options = TaskOptions.create(
            self.setting, min_plan_length, max_plan_length, withhold, require
        )
        self.task: Task | None = None
        self.last_obs = np.zeros(OBS_SHAPE, np.uint8)
        super().__init__(
            room_size=ROOM_SIZE,
            num_rows=3,
            num_cols=3,
            max_steps=max_steps,
            render_mode=render_mode,
            **kwargs,
        )
        self.observation_space = spaces.Box(0, 255, OBS_SHAPE, np.float32)

    # ----- observation ----------------------------------------------------------------------
    def gen_obs(self) -> np.ndarray:  # replaces minigrid's egocentric view (and its cost)
        self.last_obs = observe(self)
        return self.last_obs.astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        info = {"mission": self.mission, "plan_length": self.task.plan_length}
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, {"mission": self.mission}

    # ----- generation -----------------------------------------------------------------------
    def gen_mission(self) -> None:  # required by RoomGridLevel; generation is in _gen_grid
        raise NotImplementedError

    def _generate(self) -> Task:
        raise NotImplementedError

    def _gen_grid(self, width: int, height: int) -> None:
        from parl.envs.babyai.planner import shortest_plan

        for _ in range(MAX_TRIES):
            RoomGrid._gen_grid(self, width, height)
            self.carrying = None
            try:
                task = self._generate()
            except Reject:
                continue
            if not self._unblocked(task):
                continue
            self.task = task
            self.instrs = PickupInstr(ObjDesc(task.target.type, task.target.color))
            plan = shortest_plan(self)
            if plan is not None and len(plan) == task.plan_length:
                break
        else:
            raise ParlError(f"{self.setting}: no valid layout in {MAX_TRIES} draws")
        self.surface = self.instrs.surface(self)
        self.mission = self.surface

    def _unblocked(self, task: Task) -> bool:
        reached = flood(self, locked_passable=True)
        for k, obj in enumerate(self.grid.grid):
            if obj is None or obj.type == "wall":
                continue
            pos = (k % self.width, k // self.width)
            if obj.type == "door" and pos not in reached:
                return False
            if obj.type != "door" and not touches(reached, pos):
                return False
        return True

    # ----- building blocks ------------------------------------------------------------------
    def door_colours(self) -> list[str]:
        return [c for c in COLOR_NAMES if self.options.allowed(c, "door")]

    def connect(self, a: Room, b: Room, door: Door) -> Door:
        """Put ``door`` in the wall between adjacent rooms ``a`` and ``b``."""
        ra, rb = self.get_room(*a), self.get_room(*b)
        idx = ra.neighbors.index(rb)
        pos = ra.door_pos[idx]
        self.grid.set(*pos, door)
        door.cur_pos = pos
        ra.doors[idx] = door
        rb.doors[(idx + 2) % 4] = door
        return door

    def lock(self, outer: Room, inner: Room, colour: str) -> Door:
        self.get_room(*inner).locked = True
        return self.connect(outer, inner, Door(colour, is_locked=True))

    def connect_rooms(self, rooms: list[Room], extra: float = 0.25) -> None:
        """Join ``rooms`` with open doors: a random spanning tree plus some extra edges."""
        colours = self.door_colours()
        start = self._rand_elem(rooms)
        inside = {start}
        edges = [(a, b) for a in rooms for b in rooms if a < b and _adjacent(a, b)]
        while len(inside) < len(rooms):
            frontier = [(a, b) for a, b in edges if (a in inside) != (b in inside)]
            a, b = frontier[self._rand_int(0, len(frontier))]
            self.connect(a, b, Door(self._rand_elem(colours), is_open=True))
            inside |= {a, b}
            edges.remove((a, b))
        for a, b in edges:
            ra = self.get_room(*a)
            if (
                ra.doors[ra.neighbors.index(self.get_room(*b))] is None
                and self._rand_float(0, 1) < extra
            ):
                self.connect(a, b, Door(self._rand_elem(colours), is_open=True))

    def place_agent_in(self, rooms: list[Room]) -> None:
        room = self.get_room(*self._rand_elem(rooms))
        x0, y0 = room.top
        cells = [(x0 + dx, y0 + dy) for dx in range(1, 4) for dy in range(1, 4)]
        self.agent_pos = np.array(self._rand_elem(cells))
        self.agent_dir = self._rand_int(0, 4)

    def place(self, obj: WorldObj, room: Room) -> WorldObj:
        """Put ``obj`` on a free cell of ``room`` that is not next to a door or on the agent."""
        r = self.get_room(*room)
        x0, y0 = r.top
        agent = (int(self.agent_pos[0]), int(self.agent_pos[1]))
        cells = []
        for dx in range(1, ROOM_SIZE - 1):
            for dy in range(1, ROOM_SIZE - 1):
                cell = (x0 + dx, y0 + dy)
                if cell == agent or self.grid.get(*cell) is not None:
                    continue
                if any(
                    (o := self.grid.get(*n)) is not None and o.type == "door"
                    for n in neighbours(cell)
                ):
                    continue
                cells.append(cell)
        if not cells:
            raise Reject(f"room {room} is full")
        cell = cells[self._rand_int(0, len(cells))]
        self.grid.set(*cell, obj)
        obj.init_pos = cell
        obj.cur_pos = cell
        return obj

    def sample_distractors(
        self, n: int, used: set[Combo], types: tuple[str, ...]
    ) -> list[tuple[str, str]]:
        """``n`` (colour, type) pairs, unique, not in ``used`` and not withheld."""
        pool = [
            (c, t)
            for t in types
            for c in COLOR_NAMES
            if (c, t) not in used and self.options.allowed(c, t)
        ]
        if len(pool) < n:
            raise ParlError(f"{self.setting}: too few allowed objects for {n} distractors")
        idx = self.np_random.choice(len(pool), size=n, replace=False)
        return [pool[int(i)] for i in idx]

    @staticmethod
    def make_object(colour: str, kind: str) -> WorldObj:
        return OBJECT_CLASSES[kind](colour)
