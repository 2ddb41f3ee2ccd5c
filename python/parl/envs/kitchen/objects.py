"""The six object categories: shape instances, randomised sizes, colours and grasps.

An object is one rigid body (mass 0.2 kg, friction 0.9) whose origin is its bottom centre. Each
category has three shape **variants**; variants 0 and 1 are the training instances and variant 2
is held out for the new-environment split (:data:`HELDOUT_VARIANT`). Sizes are drawn per object.

| category | variants (0, 1, 2 = held out) |
|---|---|
| bowl | hollow bowls of 12, 10 or 9 tilted wall slabs on a base disc (2: wide and shallow) |
| mug | cylinder + box handle; cylinder + 3-bar handle; (2) squat, wide mug |
| pan | pot with two side handles; pan with one long handle and a stub; (2) wide, shallow |
| medicine-bottle | cylinder + white cap; square bottle + cap; (2) tall slim cylinder + cap |
| water-bottle | cylinder + neck + cap; square body + neck; (2) tall narrow cylinder |
| food | sphere; box; (2) short cylinder (a can) |

**Grasps** are fixed gripper poses in the object frame (:class:`Grasp`): top grasps (approach
straight down, fingers across the top), side grasps (approach horizontally), rim pinches for bowls
and handle grasps for pans. Which grasps are collision-free is left to the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from parl.envs.kitchen.geometry import COLOURS, Part, box, cylinder, sphere
from parl.errors import InputError
from parl.language.domains import KITCHEN_COLORS, KITCHEN_TYPES

CATEGORIES = KITCHEN_TYPES
COLOUR_NAMES = KITCHEN_COLORS
VARIANTS = (0, 1, 2)
HELDOUT_VARIANT = 2
MASS = 0.2
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class Grasp:
    """A gripper pose in the object frame; ``kind`` is ``top``, ``side``, ``rim`` or ``handle``."""

    kind: str
    pos: tuple[float, float, float]
    orn: Quat


@dataclass(frozen=True)
class ObjectSpec:
    """One object instance: category, colour, shape variant and sampled sizes (metres)."""

    category: str
    colour: str
    variant: int
    size: tuple[float, ...]

    @property
    def name(self) -> str:
        return f"{self.colour} {self.category}"

    @property
    def words(self) -> tuple[str, str]:
        return self.colour, self.category

    @property
    def height(self) -> float:
        return _height(self)

    def parts(self) -> list[Part]:
        return _PARTS[self.category](self)

    def grasps(self) -> list[Grasp]:
        return _grasps(self)


def sample_spec(
    rng: np.random.Generator, category: str, colour: str, variants: tuple[int, ...] = (0, 1)
) -> ObjectSpec:
    """An instance of ``category`` in ``colour`` with a variant from ``variants``."""
    if category not in CATEGORIES:
        raise InputError(f"unknown object category {category!r}; known: {', '.join(CATEGORIES)}")
    if colour not in COLOUR_NAMES:
        raise InputError(f"unknown colour {colour!r}; known: {', '.join(COLOUR_NAMES)}")
    variant = int(variants[int(rng.integers(0, len(variants)))])
    if variant not in VARIANTS:
        raise InputError(f"unknown variant {variant}; known: {VARIANTS}")
    lo, hi = np.asarray(_SIZES[category][variant], float).T
    size = tuple(float(x) for x in rng.uniform(lo, hi))
    return ObjectSpec(category, colour, variant, size)


# (low, high) of each size parameter per variant
_SIZES: dict[str, dict[int, list[tuple[float, float]]]] = {
    # radius, height
    "bowl": {0: [(0.06, 0.085), (0.045, 0.065)], 1: [(0.06, 0.08), (0.05, 0.07)],
             2: [(0.075, 0.09), (0.04, 0.05)]},
    # radius, height
    "mug": {0: [(0.035, 0.044), (0.08, 0.105)], 1: [(0.035, 0.042), (0.08, 0.1)],
            2: [(0.042, 0.045), (0.07, 0.08)]},
    # radius, height
    "pan": {0: [(0.11, 0.135), (0.045, 0.06)], 1: [(0.10, 0.125), (0.04, 0.055)],
            2: [(0.125, 0.14), (0.035, 0.045)]},
    # radius (half side), height
    "medicine-bottle": {0: [(0.018, 0.026), (0.06, 0.085)], 1: [(0.018, 0.025), (0.06, 0.08)],
                        2: [(0.016, 0.02), (0.085, 0.1)]},
    # radius (half side), total height
    "water-bottle": {0: [(0.028, 0.036), (0.16, 0.22)], 1: [(0.027, 0.033), (0.16, 0.2)],
                     2: [(0.025, 0.029), (0.2, 0.23)]},
    # sphere: radius; box: half x, half y, half z; can: radius, height
    "food": {0: [(0.03, 0.045)], 1: [(0.03, 0.044), (0.025, 0.04), (0.025, 0.05)],
             2: [(0.028, 0.04), (0.05, 0.09)]},
}  # fmt: skip


def _height(s: ObjectSpec) -> float:
    if s.category == "food":
        return (2 * s.size[0], 2 * s.size[-1], s.size[-1])[s.variant]
    return s.size[1]


def _rgba(s: ObjectSpec):
    return COLOURS[s.colour]


def _bowl(s: ObjectSpec) -> list[Part]:
    r, h = s.size
    n = {0: 12, 1: 10, 2: 9}[s.variant]
    base_ratio = {0: 0.6, 1: 0.72, 2: 0.55}[s.variant]
    c = _rgba(s)
    t = 0.006
    rb = r * base_ratio
    parts = [cylinder((0, 0, 0.004), rb, 0.008, c)]
    # a wall slab from (rb, z = 0.004) to (r, h), tilted outwards
    run, rise = r - rb, h - 0.004
    slant = math.hypot(run, rise)
    tilt = math.atan2(run, rise)
    rm = (rb + r) / 2 - t / 2
    half_w = math.pi * (r + rb) / 2 / n * 1.08
    for k in range(n):
        a = 2 * math.pi * k / n
        q = _euler_zy(a, tilt)
        pos = (rm * math.cos(a), rm * math.sin(a), 0.004 + rise / 2)
        parts.append(box(pos, (t / 2, half_w, slant / 2), c, q))
    return parts


def _mug(s: ObjectSpec) -> list[Part]:
    r, h = s.size
    c = _rgba(s)
    parts = [cylinder((0, 0, h / 2), r, h, c)]
    if s.variant == 1:
        parts += [
            box((r + 0.008, 0, h * 0.75), (0.01, 0.006, 0.005), c),
            box((r + 0.008, 0, h * 0.3), (0.01, 0.006, 0.005), c),
            box((r + 0.016, 0, h * 0.525), (0.004, 0.006, h * 0.23), c),
        ]
    else:
        parts.append(box((r + 0.01, 0, h * 0.55), (0.012, 0.006, h * 0.28), c))
    return parts


def _pan(s: ObjectSpec) -> list[Part]:
    r, h = s.size
    c = _rgba(s)
    parts = [cylinder((0, 0, h / 2), r, h, c)]
    hz = h - 0.008
    if s.variant == 1:
        parts.append(box((r + 0.05, 0, hz), (0.05, 0.012, 0.006), c))
        parts.append(box((-r - 0.015, 0, hz), (0.015, 0.012, 0.006), c))
    else:
        for sign in (1, -1):
            parts.append(box((sign * (r + 0.022), 0, hz), (0.022, 0.012, 0.006), c))
    return parts


def _medicine(s: ObjectSpec) -> list[Part]:
    r, h = s.size
    c, white = _rgba(s), COLOURS["white"]
    cap = min(0.018, 0.25 * h)
    body_h = h - cap
    if s.variant == 1:
        body = box((0, 0, body_h / 2), (r, r, body_h / 2), c)
    else:
        body = cylinder((0, 0, body_h / 2), r, body_h, c)
    return [body, cylinder((0, 0, body_h + cap / 2), r * 0.85, cap, white)]


def _water(s: ObjectSpec) -> list[Part]:
    r, h = s.size
    c, white = _rgba(s), COLOURS["white"]
    neck_h = 0.05
    body_h = h - neck_h
    if s.variant == 1:
        body = box((0, 0, body_h / 2), (r, r, body_h / 2), c)
    else:
        body = cylinder((0, 0, body_h / 2), r, body_h, c)
    neck = cylinder((0, 0, body_h + (neck_h - 0.015) / 2), r * 0.45, neck_h - 0.015, c)
    cap = cylinder((0, 0, h - 0.0075), r * 0.5, 0.015, white)
    return [body, neck, cap]


def _food(s: ObjectSpec) -> list[Part]:
    c = _rgba(s)
    if s.variant == 0:
        return [sphere((0, 0, s.size[0]), s.size[0], c)]
    if s.variant == 1:
        hx, hy, hz = s.size
        return [box((0, 0, hz), (hx, hy, hz), c)]
    r, h = s.size
    return [cylinder((0, 0, h / 2), r, h, c)]


_PARTS = {
    "bowl": _bowl,
    "mug": _mug,
    "pan": _pan,
    "medicine-bottle": _medicine,
    "water-bottle": _water,
    "food": _food,
}


# ----- grasps -------------------------------------------------------------------------------
def _quat_from_axes(x: np.ndarray, z: np.ndarray) -> Quat:
    """The rotation whose columns are x, z x x, z."""
    x = x / np.linalg.norm(x)
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    m = np.stack([x, y, z], axis=1)
    return _quat_from_matrix(m)


def _quat_from_matrix(m: np.ndarray) -> Quat:
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = (
            0.25 * s,
            (m[2, 1] - m[1, 2]) / s,
            (m[0, 2] - m[2, 0]) / s,
            (m[1, 0] - m[0, 1]) / s,
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (
            (m[2, 1] - m[1, 2]) / s,
            0.25 * s,
            (m[0, 1] + m[1, 0]) / s,
            (m[0, 2] + m[2, 0]) / s,
        )
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (
            (m[0, 2] - m[2, 0]) / s,
            (m[0, 1] + m[1, 0]) / s,
            0.25 * s,
            (m[1, 2] + m[2, 1]) / s,
        )
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (
            (m[1, 0] - m[0, 1]) / s,
            (m[0, 2] + m[2, 0]) / s,
            (m[1, 2] + m[2, 1]) / s,
            0.25 * s,
        )
    return (float(x), float(y), float(z), float(w))  # fmt: skip


def _euler_zy(yaw: float, tilt: float) -> Quat:
    """Yaw about z after tilting about y (for bowl wall slabs)."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    cy, sy = math.cos(tilt), math.sin(tilt)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    return _quat_from_matrix(rz @ ry)


DOWN = np.array([0.0, 0.0, -1.0])


def top_grasp(x: float, y: float, z: float, finger_angle: float, kind: str = "top") -> Grasp:
    """Approach straight down to fingertips at (x, y, z), fingers along ``finger_angle``."""
    fx = np.array([math.cos(finger_angle), math.sin(finger_angle), 0.0])
    return Grasp(kind, (x, y, z), _quat_from_axes(fx, DOWN))


def side_grasp(z: float, direction: float) -> Grasp:
    """Approach horizontally from ``direction`` to the axis at height z, fingers horizontal."""
    a = -np.array([math.cos(direction), math.sin(direction), 0.0])
    fx = np.array([-math.sin(direction), math.cos(direction), 0.0])
    return Grasp("side", (0.0, 0.0, z), _quat_from_axes(fx, a))


def _grasps(s: ObjectSpec) -> list[Grasp]:
    h = s.height
    if s.category == "bowl":
        r = s.size[0] - 0.003
        return [
            top_grasp(r * math.cos(a), r * math.sin(a), h - 0.02, a, "rim")
            for a in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)
        ]
    if s.category == "pan":
        r, ph = s.size
        xs = (r + 0.06, r + 0.03) if s.variant == 1 else (r + 0.022, -r - 0.022)
        return [
            top_grasp(x, 0.0, ph - 0.012, ang, "handle")
            for x in xs
            for ang in (math.pi / 2, math.pi / 2 + 0.3)
        ]
    depth = min(0.03, 0.5 * h)
    tops = [top_grasp(0.0, 0.0, h - depth, k * math.pi / 4) for k in range(4)]
    zs = min(max(0.5 * h, 0.025), h - 0.005)
    sides = [side_grasp(zs, k * math.pi / 4) for k in range(8)]
    return sides + tops
