"""Independent checks of a kitchen scene, for tests and benchmarks (exact PyBullet distances).

* :func:`clearance`: the smallest distance from a body to every other body (negative when they
  interpenetrate);
* :func:`inside`: whether an object's footprint lies in a region, resting on it, under its roof;
* :func:`surface_errors`: the distance of each observed point to its slot body's true surface
  (collision geometry, probed with a 0.1 mm sphere).
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from parl.envs.kitchen.observation import Observation, slot_bodies
from parl.envs.kitchen.world import KitchenWorld

PROBE = 1e-4


def clearance(world: KitchenWorld, body: int, reach: float = 0.05) -> float:
    """Distance from ``body`` to the nearest other body within ``reach`` (inf if none)."""
    best = np.inf
    for other in [*world.fixtures.values(), *world.bodies]:
        if other == body:
            continue
        pts = p.getClosestPoints(body, other, reach, physicsClientId=world.client)
        if pts:
            best = min(best, min(c[8] for c in pts))
    return float(best)


def inside(world: KitchenWorld, i: int, loc: str, tol: float = 1e-6) -> bool:
    """Object ``i``'s AABB lies within region ``loc`` (xy), its bottom on the surface (4 mm)."""
    r = world.regions[loc]
    lo, hi = p.getAABB(world.bodies[i], -1, physicsClientId=world.client)
    ok = r.xmin - tol <= lo[0] and hi[0] <= r.xmax + tol
    ok = ok and r.ymin - tol <= lo[1] and hi[1] <= r.ymax + tol and abs(lo[2] - r.z) < 0.004
    return bool(ok and (r.zmax is None or hi[2] <= r.zmax))


def surface_errors(world: KitchenWorld, obs: Observation, stride: int = 1) -> np.ndarray:
    """|distance| of every ``stride``-th point of each visible slot to that slot's body."""
    c = world.client
    col = p.createCollisionShape(p.GEOM_SPHERE, radius=PROBE, physicsClientId=c)
    probe = p.createMultiBody(0, col, -1, [0, 0, -9], physicsClientId=c)
    errs = []
    try:
        for k, body in enumerate(slot_bodies(world)):
            if body < 0 or not obs.object_mask[k]:
                continue
            for pt in obs.points[k, ::stride, :3]:
                p.resetBasePositionAndOrientation(
                    probe, pt.tolist(), (0, 0, 0, 1), physicsClientId=c
                )
                cps = p.getClosestPoints(probe, body, 0.05, physicsClientId=c)
                errs.append(abs(min(cp[8] for cp in cps) + PROBE) if cps else 0.05)
    finally:
        p.removeBody(probe, physicsClientId=c)
    return np.asarray(errs)
