"""Procedural kitchens: two counters, a sink between them, a top shelf and an open cabinet.

Frame: x runs along the counters (left is -x as the front cameras see it), the back wall is the
plane y = 0, counters occupy y in [-depth, 0], z is up, the floor is z = 0.

* **left-counter / right-counter**: boxes from the floor, top at ``height``; region = top face.
* **sink**: an open basin (bottom plate + 4 walls, rim flush with the counter tops) in a unit
  between the counters; region = basin bottom.
* **top-shelf**: a plank on the wall above one counter; region = plank top.
* **cabinet**: an open-front box (floor, roof, 2 sides, back) on the wall above the other counter;
  region = interior floor, bounded above by the roof (``zmax``); objects go in and out along -y.

Two layout **families**: ``"train"`` (cabinet above the left counter, shelf above the right one)
and ``"heldout"`` (mirrored, with dimensions drawn from other ranges), for the new-environment
split. Each location is one body, so its pixels form one point cloud.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parl.envs.kitchen.geometry import COLOURS, Part, box, create_body
from parl.errors import InputError

FAMILIES = ("train", "heldout")
LOCATIONS = ("left-counter", "right-counter", "top-shelf", "sink", "cabinet")
WALL = 0.02  # thickness of sink walls, cabinet walls and planks
UP = (0.0, 0.0, 1.0)
OUT = (0.0, -1.0, 0.0)

#: (low, high) of each dimension per family.
RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "train": {
        "height": (0.85, 0.92),
        "depth": (0.55, 0.62),
        "left_width": (0.6, 0.8),
        "right_width": (0.6, 0.8),
        "sink_x": (0.34, 0.40),
        "sink_y": (0.30, 0.35),
        "sink_depth": (0.16, 0.19),
        "shelf_width": (0.55, 0.7),
        "shelf_depth": (0.22, 0.26),
        "shelf_above": (0.45, 0.52),
        "cab_width": (0.5, 0.65),
        "cab_depth": (0.28, 0.32),
        "cab_height": (0.22, 0.28),
        "cab_above": (0.42, 0.48),
    },
    "heldout": {
        "height": (0.92, 0.98),
        "depth": (0.62, 0.66),
        "left_width": (0.8, 0.9),
        "right_width": (0.8, 0.9),
        "sink_x": (0.40, 0.44),
        "sink_y": (0.35, 0.37),
        "sink_depth": (0.19, 0.21),
        "shelf_width": (0.7, 0.8),
        "shelf_depth": (0.26, 0.28),
        "shelf_above": (0.52, 0.56),
        "cab_width": (0.65, 0.72),
        "cab_depth": (0.32, 0.34),
        "cab_height": (0.28, 0.31),
        "cab_above": (0.48, 0.52),
    },
}


@dataclass(frozen=True)
class Region:
    """A location's support rectangle at height ``z``; ``zmax`` bounds it above (cabinet)."""

    name: str
    xmin: float
    xmax: float
    ymin: float
    ymax: float
    z: float
    zmax: float | None
    open_dir: tuple[float, float, float]

    @property
    def centre(self) -> tuple[float, float]:
        return (self.xmin + self.xmax) / 2, (self.ymin + self.ymax) / 2


@dataclass(frozen=True)
class KitchenLayout:
    """The sampled dimensions of one kitchen (metres) and its family."""

    family: str
    height: float
    depth: float
    left_width: float
    right_width: float
    sink_x: float
    sink_y: float
    sink_depth: float
    shelf_width: float
    shelf_depth: float
    shelf_above: float
    cab_width: float
    cab_depth: float
    cab_height: float
    cab_above: float

    @classmethod
    def sample(cls, rng: np.random.Generator, family: str = "train") -> KitchenLayout:
        if family not in FAMILIES:
            raise InputError(f"unknown layout family {family!r}; known: {', '.join(FAMILIES)}")
        dims = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in RANGES[family].items()}
        return cls(family=family, **dims)

    # ----- derived geometry -----------------------------------------------------------------
    @property
    def sink_unit(self) -> float:
        return self.sink_x + 2 * WALL

    @property
    def x_left(self) -> tuple[float, float]:
        x0 = -(self.left_width + self.sink_unit + self.right_width) / 2
        return x0, x0 + self.left_width

    @property
    def x_sink(self) -> tuple[float, float]:
        a = self.x_left[1]
        return a, a + self.sink_unit

    @property
    def x_right(self) -> tuple[float, float]:
        a = self.x_sink[1]
        return a, a + self.right_width

    def _wall_unit_x(self, which: str) -> tuple[float, float]:
        """x range of the cabinet or the shelf, centred over its counter."""
        cab_left = self.family == "train"
        over_left = (which == "cabinet") == cab_left
        lo, hi = self.x_left if over_left else self.x_right
        width = self.cab_width if which == "cabinet" else self.shelf_width
        width = min(width, hi - lo - 0.02)
        c = (lo + hi) / 2
        return c - width / 2, c + width / 2

    def regions(self) -> dict[str, Region]:
        """The five locations' support regions."""
        h, d = self.height, self.depth
        sx0, sx1 = self.x_sink
        sy0 = -d / 2 - self.sink_y / 2
        cx0, cx1 = self._wall_unit_x("cabinet")
        hx0, hx1 = self._wall_unit_x("shelf")
        cab_floor = h + self.cab_above + WALL
        return {
            "left-counter": Region("left-counter", *self.x_left, -d, 0.0, h, None, UP),
            "right-counter": Region("right-counter", *self.x_right, -d, 0.0, h, None, UP),
            "top-shelf": Region(
                "top-shelf", hx0, hx1, -self.shelf_depth, 0.0, h + self.shelf_above, None, UP
            ),
            "sink": Region(
                "sink",
                sx0 + WALL,
                sx1 - WALL,
                sy0,
                sy0 + self.sink_y,
                h - self.sink_depth,
                None,
                UP,
            ),
            "cabinet": Region(
                "cabinet",
                cx0 + WALL,
                cx1 - WALL,
                -self.cab_depth,
                -WALL,
                cab_floor,
                cab_floor + self.cab_height,
                OUT,
            ),
        }

    # ----- bodies ---------------------------------------------------------------------------
    def build(self, client: int, decor: bool = False) -> dict[str, int]:
        """Create the fixtures; returns body ids by name (the 5 locations, ``furniture``, ...).

        The wall and floor have collision shapes but, unless ``decor``, no visual shapes: they
        are not objects, and leaving them out of the renderer halves its cost.
        """
        h, d = self.height, self.depth
        stone, wood = COLOURS["stone"], COLOURS["wood"]
        bodies: dict[str, int] = {}

        def counter(x: tuple[float, float]) -> int:
            parts = [box((0, 0, -h / 2), ((x[1] - x[0]) / 2, d / 2, h / 2), stone)]
            return create_body(client, parts, ((x[0] + x[1]) / 2, -d / 2, h))

        bodies["left-counter"] = counter(self.x_left)
        bodies["right-counter"] = counter(self.x_right)
        r = self.regions()
        bodies["sink"] = create_body(client, self._basin(r["sink"]), (0, 0, 0))
        bodies["top-shelf"] = create_body(client, self._shelf(r["top-shelf"]), (0, 0, 0))
        bodies["cabinet"] = create_body(client, self._cabinet(r["cabinet"]), (0, 0, 0))
        # the sink unit below and around the basin (not a location)
        sx0, sx1 = self.x_sink
        sink = r["sink"]
        below = sink.z - WALL - 0.01
        cx = (sx0 + sx1) / 2
        unit = [box((cx, -d / 2, below / 2), ((sx1 - sx0) / 2, d / 2, below / 2), wood)]
        front = sink.ymin - WALL
        back = sink.ymax + WALL
        slab = 0.03
        unit.append(
            box(
                (cx, (-d + front) / 2, h - slab / 2),
                ((sx1 - sx0) / 2, (front + d) / 2, slab / 2),
                stone,
            )
        )
        panel = (h - slab - below) / 2  # closes the unit's front below the counter slab
        half_x = (sx1 - sx0) / 2
        unit.append(box((cx, -d + WALL / 2, below + panel), (half_x, WALL / 2, panel), wood))
        if back < 0:
            unit.append(
                box((cx, back / 2, h - slab / 2), ((sx1 - sx0) / 2, -back / 2, slab / 2), stone)
            )
        bodies["furniture"] = create_body(client, unit, (0, 0, 0))
        x0, x1 = self.x_left[0] - 0.5, self.x_right[1] + 0.5
        wall = [box(((x0 + x1) / 2, 0.05, 1.25), ((x1 - x0) / 2, 0.05, 1.25), COLOURS["plaster"])]
        bodies["wall"] = create_body(client, wall, visual=decor)
        bodies["floor"] = self._floor(client, x0, x1, decor)
        return bodies

    def _basin(self, s: Region) -> list[Part]:
        steel = COLOURS["steel"]
        h = self.height
        cx, cy = s.centre
        hx, hy = (s.xmax - s.xmin) / 2, (s.ymax - s.ymin) / 2
        wall_h = (h - s.z + WALL) / 2
        zc = h - wall_h
        return [
            box((cx, cy, s.z - WALL / 2), (hx + WALL, hy + WALL, WALL / 2), steel),
            box((s.xmin - WALL / 2, cy, zc), (WALL / 2, hy + WALL, wall_h), steel),
            box((s.xmax + WALL / 2, cy, zc), (WALL / 2, hy + WALL, wall_h), steel),
            box((cx, s.ymin - WALL / 2, zc), (hx, WALL / 2, wall_h), steel),
            box((cx, s.ymax + WALL / 2, zc), (hx, WALL / 2, wall_h), steel),
        ]

    def _shelf(self, s: Region) -> list[Part]:
        cx, cy = s.centre
        half = ((s.xmax - s.xmin) / 2, (s.ymax - s.ymin) / 2, WALL / 2)
        return [box((cx, cy, s.z - WALL / 2), half, COLOURS["wood"])]

    def _cabinet(self, c: Region) -> list[Part]:
        wood = COLOURS["wood"]
        assert c.zmax is not None
        cx = (c.xmin + c.xmax) / 2
        hx = (c.xmax - c.xmin) / 2 + WALL
        hy = self.cab_depth / 2
        cy = -hy
        hz = (c.zmax - c.z) / 2
        zc = c.z + hz
        return [
            box((cx, cy, c.z - WALL / 2), (hx, hy, WALL / 2), wood),
            box((cx, cy, c.zmax + WALL / 2), (hx, hy, WALL / 2), wood),
            box((c.xmin - WALL / 2, cy, zc), (WALL / 2, hy, hz), wood),
            box((c.xmax + WALL / 2, cy, zc), (WALL / 2, hy, hz), wood),
            box((cx, -WALL / 2, zc), (hx - WALL, WALL / 2, hz), wood),
        ]

    def _floor(self, client: int, x0: float, x1: float, decor: bool) -> int:
        """Floor tiles of 0.5 m (the TinyRenderer drops big triangles reaching behind a camera)."""
        grey = COLOURS["grey"]
        xs = np.arange(x0, x1, 0.5)
        ys = np.arange(-2.0, 0.0, 0.5)
        parts = [box((x + 0.25, y + 0.25, -0.01), (0.25, 0.25, 0.01), grey) for x in xs for y in ys]
        if not decor:
            big = [box(((x0 + x1) / 2, -1.0, -0.01), ((x1 - x0) / 2, 1.0, 0.01), grey)]
            return create_body(client, big, visual=False)
        ids = [create_body(client, parts[i : i + 16]) for i in range(0, len(parts), 16)]
        return ids[0]
