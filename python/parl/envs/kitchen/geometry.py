"""Compound rigid bodies made of boxes and cylinders, the building block of every kitchen body.

A :class:`Part` is one primitive in the body frame; :func:`create_body` turns a list of parts into
one PyBullet body whose collision and visual shapes are the same primitives (so the rendered
surface is the collision surface). PyBullet's shape arrays hold at most 16 shapes and segfault on
more colours than that, so :func:`create_body` refuses more than :data:`MAX_PARTS` parts.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import pybullet as p

from parl.errors import InputError

MAX_PARTS = 16
SEGMENTS = 64  # visual tessellation of cylinders (facets within 0.2 mm of r = 0.14 m) and spheres
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

#: RGBA of the six colour concepts (and the colours of furniture parts).
COLOURS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.12, 0.12, 1.0),
    "green": (0.15, 0.65, 0.15, 1.0),
    "blue": (0.12, 0.25, 0.85, 1.0),
    "yellow": (0.95, 0.85, 0.15, 1.0),
    "grey": (0.5, 0.5, 0.5, 1.0),
    "brown": (0.5, 0.3, 0.12, 1.0),
    "white": (0.95, 0.95, 0.95, 1.0),
    "wood": (0.72, 0.56, 0.38, 1.0),
    "stone": (0.82, 0.8, 0.76, 1.0),
    "steel": (0.7, 0.72, 0.75, 1.0),
    "plaster": (0.9, 0.88, 0.84, 1.0),
}

IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Part:
    """A box (``half`` = half extents), a z-axis cylinder (``radius``, ``length``) or a sphere."""

    kind: str  # "box" | "cylinder" | "sphere"
    pos: Vec3
    rgba: tuple[float, float, float, float]
    half: Vec3 = (0.0, 0.0, 0.0)
    radius: float = 0.0
    length: float = 0.0
    orn: Quat = IDENTITY


def box(pos: Vec3, half: Vec3, rgba, orn: Quat = IDENTITY) -> Part:
    return Part("box", tuple(pos), tuple(rgba), half=tuple(half), orn=orn)


def cylinder(pos: Vec3, radius: float, length: float, rgba, orn: Quat = IDENTITY) -> Part:
    return Part("cylinder", tuple(pos), tuple(rgba), radius=radius, length=length, orn=orn)


def sphere(pos: Vec3, radius: float, rgba) -> Part:
    return Part("sphere", tuple(pos), tuple(rgba), radius=radius)


def yaw_quat(yaw: float) -> Quat:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def create_body(
    client: int,
    parts: list[Part],
    position: Vec3 = (0.0, 0.0, 0.0),
    orientation: Quat = IDENTITY,
    mass: float = 0.0,
    visual: bool = True,
) -> int:
    """One body from ``parts`` (body frame = ``position``/``orientation``); returns its id."""
    if not parts or len(parts) > MAX_PARTS:
        raise InputError(f"a body needs 1 to {MAX_PARTS} parts, got {len(parts)}")
    geoms = {"box": p.GEOM_BOX, "cylinder": p.GEOM_CYLINDER, "sphere": p.GEOM_SPHERE}
    col = p.createCollisionShapeArray(
        shapeTypes=[geoms[q.kind] for q in parts],
        radii=[q.radius for q in parts],
        halfExtents=[list(q.half) for q in parts],
        lengths=[q.length for q in parts],
        collisionFramePositions=[list(q.pos) for q in parts],
        collisionFrameOrientations=[list(q.orn) for q in parts],
        physicsClientId=client,
    )
    vis = -1
    if visual:
        # PyBullet tessellates cylinders and spheres coarsely (mm off the true surface), so
        # their visuals are finely tessellated unit meshes scaled to size
        meshes = mesh_files()
        vis = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_BOX if q.kind == "box" else p.GEOM_MESH for q in parts],
            halfExtents=[list(q.half) for q in parts],
            fileNames=["" if q.kind == "box" else meshes[q.kind] for q in parts],
            meshScales=[_scale(q) for q in parts],
            visualFramePositions=[list(q.pos) for q in parts],
            visualFrameOrientations=[list(q.orn) for q in parts],
            rgbaColors=[list(q.rgba) for q in parts],
            physicsClientId=client,
        )
    body = p.createMultiBody(
        baseMass=mass,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=list(position),
        baseOrientation=list(orientation),
        physicsClientId=client,
    )
    if mass > 0:
        p.changeDynamics(body, -1, lateralFriction=0.9, physicsClientId=client)
    return body


def _scale(q: Part) -> list[float]:
    if q.kind == "cylinder":
        return [q.radius, q.radius, q.length]
    if q.kind == "sphere":
        return [q.radius] * 3
    return [1.0, 1.0, 1.0]


def _cylinder_obj(n: int) -> str:
    """A unit cylinder (radius 1, length 1, centred); facets lie within 1 - cos(pi / n)."""
    a = np.arange(n) * 2 * np.pi / n
    lines = []
    for z in (-0.5, 0.5):
        lines += [f"v {np.cos(t):.7f} {np.sin(t):.7f} {z}" for t in a]
    lines += ["v 0 0 -0.5", "v 0 0 0.5"]
    bottom, top = 2 * n + 1, 2 * n + 2
    for i in range(n):
        j = (i + 1) % n
        b0, b1, t0, t1 = i + 1, j + 1, n + i + 1, n + j + 1
        lines += [f"f {b0} {b1} {t1}", f"f {b0} {t1} {t0}"]
        lines += [f"f {bottom} {b1} {b0}", f"f {top} {t0} {t1}"]
    return "\n".join(lines) + "\n"


def _sphere_obj(n: int) -> str:
    """A unit UV sphere."""
    rings, segs = n // 2, n
    lines = []
    for i in range(rings + 1):
        th = np.pi * i / rings
        for j in range(segs):
            ph = 2 * np.pi * j / segs
            lines.append(
                f"v {np.sin(th) * np.cos(ph):.7f} {np.sin(th) * np.sin(ph):.7f} {np.cos(th):.7f}"
            )
    for i in range(rings):
        for j in range(segs):
            a = i * segs + j + 1
            b = i * segs + (j + 1) % segs + 1
            c, d = a + segs, b + segs
            lines += [f"f {a} {c} {d}", f"f {a} {d} {b}"]
    return "\n".join(lines) + "\n"


@cache
def mesh_files() -> dict[str, str]:
    """Paths of the unit cylinder and sphere OBJ files (written once to a cache directory)."""
    root = Path(
        os.environ.get("PARL_KITCHEN_MESHES", Path(tempfile.gettempdir()) / "parl-kitchen-meshes")
    )
    root.mkdir(parents=True, exist_ok=True)
    out = {}
    for kind, text in (
        ("cylinder", _cylinder_obj(SEGMENTS)),
        ("sphere", _sphere_obj(SEGMENTS * 3 // 4)),
    ):
        path = root / f"unit_{kind}_{SEGMENTS}.obj"  # the name changes with the tessellation
        if not path.exists() or path.read_text() != text:
            tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        out[kind] = str(path)
    return out
