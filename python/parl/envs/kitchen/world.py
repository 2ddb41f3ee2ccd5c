"""The simulated kitchen: a PyBullet scene with pick/place feasibility decided by geometry.

:class:`KitchenWorld` owns one DIRECT PyBullet client. :meth:`KitchenWorld.build` resets the
simulation and creates the fixtures of a :class:`~parl.envs.kitchen.layout.KitchenLayout`, the
gripper and the objects (each placed by the same sampler ``place`` uses).

**Feasibility** (teleport checks with exact distances from ``getClosestPoints``; an object or
the gripper collides when it comes within :data:`CLEARANCE` of another body):

* ``(pick X L)``: nothing is held, X is in the scene and in region L, and some grasp of X has a
  collision-free pre-grasp (3 cm back along the approach), grasp (the open fingers straddle X),
  and retreat (gripper and X lifted 5 mm, then moved 4, 8 and 12 cm along L's open direction:
  up, or out through the cabinet front).
* ``(place X L)``: X is held and some sampled pose inside L (random yaw, footprint inside the
  region rectangle, 2 mm above its surface, below the cabinet roof) is collision-free and admits
  a grasp whose approach path (the retreat in reverse) is free. The held object may be regrasped,
  so place may use any grasp of X. Capacity follows from geometry: a full region has no pose, and
  the cabinet takes objects up to its interior height less 8 mm (2 mm drop gap, 5 mm lift to slide
  out, 1 mm clearance).

The held object is parked, upright and static, at a holding pose in front of the counters
(visible to the cameras). Placement samples derive from ``(scene seed, step, action)`` so that a
plan simulated by the planner replays identically in the environment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p

from parl.actions import AbstractAction
from parl.envs.kitchen.geometry import create_body, yaw_quat
from parl.envs.kitchen.gripper import PARK, PREGRASP, create_gripper
from parl.envs.kitchen.layout import LOCATIONS, KitchenLayout, Region
from parl.envs.kitchen.objects import MASS, Grasp, ObjectSpec
from parl.envs.kitchen.render_cache import RenderCache
from parl.errors import InputError
from parl.language.domains import kitchen_schema

CLEARANCE = 0.001
DROP = 0.002  # objects are placed this far above their support
PLACE_TRIES = 40
RETREAT = (0.04, 0.08, 0.12)
LIFT = 0.005
IN_REGION_TOL = 0.003

SCHEMA = kitchen_schema()
Pose = tuple[tuple[float, float, float], tuple[float, float, float, float]]


@dataclass
class Outcome:
    """What an abstract action did: ``success`` and, on failure, the reason."""

    success: bool
    reason: str = ""


@dataclass
class Snapshot:
    """The dynamic state: object poses and the held object."""

    poses: list[Pose]
    held: int | None


class KitchenWorld:
    """One PyBullet kitchen scene with objects and a floating gripper."""

    def __init__(self, decor: bool = False) -> None:
        self.client = p.connect(p.DIRECT)
        self.decor = decor
        self.layout: KitchenLayout | None = None
        self.regions: dict[str, Region] = {}
        self.fixtures: dict[str, int] = {}
        self.specs: list[ObjectSpec] = []
        self.bodies: list[int] = []
        self.held: int | None = None
        self.gripper = -1
        self.seed = 0
        self.render_cache: RenderCache | None = RenderCache()
        """The scene's camera images by state (cleared by :meth:`build`; None: render always)."""

    def close(self) -> None:
        if self.render_cache is not None:
            self.render_cache.close()
        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ----- construction ----------------------------------------------------------------------
    def build(
        self,
        layout: KitchenLayout,
        specs: list[ObjectSpec],
        locations: list[str],
        seed: int = 0,
        rng: np.random.Generator | None = None,
        poses: list[Pose] | None = None,
    ) -> list[bool]:
        """Reset and build the scene; object i goes into ``locations[i]`` (or ``poses[i]``).

        Returns, per object, whether it could be placed; an object that fits nowhere is removed
        from the scene (``specs`` then lists only the placed ones).
        """
        if len(specs) != len(locations):
            raise InputError("build needs one location per object")
        for loc in locations:
            if loc not in LOCATIONS:
                raise InputError(f"unknown location {loc!r}; known: {', '.join(LOCATIONS)}")
        c = self.client
        if self.render_cache is not None:
            self.render_cache.clear()
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        self.layout, self.seed = layout, seed
        self.regions = layout.regions()
        self.fixtures = layout.build(c, decor=self.decor)
        self.gripper = create_gripper(c)
        self.specs, self.bodies, self.held = [], [], None
        rng = rng if rng is not None else np.random.default_rng(seed)
        placed = []
        for i, (spec, loc) in enumerate(zip(specs, locations, strict=True)):
            body = create_body(c, spec.parts(), (0.0, 0.0, -5.0 - i), mass=MASS)
            self.specs.append(spec)
            self.bodies.append(body)
            k = len(self.bodies) - 1
            if poses is not None:
                self._set_pose(body, poses[i])
                placed.append(True)
                continue
            found = self._sample_place(k, self.regions[loc], rng)
            if found is None:
                p.removeBody(body, physicsClientId=c)
                self.specs.pop()
                self.bodies.pop()
                placed.append(False)
            else:
                self._set_pose(body, found[0])
                placed.append(True)
        return placed

    @property
    def hold_pose(self) -> Pose:
        assert self.layout is not None
        lay = self.layout
        return ((0.0, -lay.depth - 0.3, lay.height + 0.3), (0.0, 0.0, 0.0, 1.0))

    # ----- state -----------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        return Snapshot([self._pose(b) for b in self.bodies], self.held)

    def restore(self, snap: Snapshot) -> None:
        for b, pose in zip(self.bodies, snap.poses, strict=True):
            self._set_pose(b, pose)
        if self.held != snap.held:
            if self.held is not None:
                self._set_mass(self.bodies[self.held], MASS)
            if snap.held is not None:
                self._set_mass(self.bodies[snap.held], 0.0)
        self.held = snap.held

    def settle(self, seconds: float = 1.0) -> None:
        """Step the physics (240 Hz) for ``seconds``."""
        for _ in range(int(round(240 * seconds))):
            p.stepSimulation(physicsClientId=self.client)

    def region_of(self, i: int) -> str | None:
        """The location object ``i`` rests in (footprint inside, bottom on the surface)."""
        if self.held == i:
            return None
        lo, hi = self._aabb(self.bodies[i])
        pos = self._pose(self.bodies[i])[0]
        for name, r in self.regions.items():
            t = IN_REGION_TOL
            inside = (
                lo[0] >= r.xmin - t
                and hi[0] <= r.xmax + t
                and lo[1] >= r.ymin - t
                and hi[1] <= r.ymax + t
            )
            on = abs(pos[2] - r.z) < 0.01 and (r.zmax is None or hi[2] <= r.zmax + t)
            if inside and on:
                return name
        return None

    def locations(self) -> list[str | None]:
        return [self.region_of(i) for i in range(len(self.bodies))]

    # ----- abstract actions ------------------------------------------------------------------
    def find(self, words: frozenset[str] | tuple[str, ...]) -> int | None:
        """The index of the object named by ``words`` (a colour and a type), None if absent."""
        words = frozenset(words)
        for i, s in enumerate(self.specs):
            if words <= {s.colour, s.category}:
                return i
        return None

    def resolve(self, action: AbstractAction) -> tuple[int, str]:
        """Object index and location of an action; raises on bad words or absent objects."""
        SCHEMA.validate_pattern(action, complete=True)
        obj, loc = action.args
        i = self.find(obj)
        if i is None:
            present = ", ".join(s.name for s in self.specs) or "nothing"
            name = " ".join(action._display[0])
            raise InputError(f"{action}: there is no {name} in this scene (it holds {present})")
        return i, next(iter(loc))

    def _place_rng(self, action: AbstractAction, step: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, step, SCHEMA.action_index[action]])

    def check(self, action: AbstractAction, step: int = 0) -> Outcome:
        """Whether ``action`` would succeed as step ``step`` (absent objects: infeasible)."""
        try:
            i, loc = self.resolve(action)
        except InputError as exc:
            return Outcome(False, str(exc))
        if action.verb == "pick":
            return self._check_pick(i, loc)
        if self.held != i:
            return Outcome(False, "not holding it")
        snap = self.snapshot()
        found = self._sample_place(i, self.regions[loc], self._place_rng(action, step))
        self.restore(snap)
        return Outcome(found is not None, "" if found else "no collision-free pose")

    def execute(self, action: AbstractAction, step: int = 0, strict: bool = False) -> Outcome:
        """Do ``action`` if feasible; the place pose derives from ``(seed, step, action)``.

        With ``strict``, bad words and absent objects raise instead of failing.
        """
        try:
            i, loc = self.resolve(action)
        except InputError as exc:
            if strict:
                raise
            return Outcome(False, str(exc))
        if action.verb == "pick":
            out = self._check_pick(i, loc)
            if out.success:
                self.held = i
                self._set_mass(self.bodies[i], 0.0)
                self._set_pose(self.bodies[i], self.hold_pose)
            return out
        if self.held != i:
            return Outcome(False, "not holding it")
        found = self._sample_place(i, self.regions[loc], self._place_rng(action, step))
        if found is None:
            self._set_pose(self.bodies[i], self.hold_pose)
            return Outcome(False, "no collision-free pose")
        self._set_pose(self.bodies[i], found[0])
        self._set_mass(self.bodies[i], MASS)
        self.held = None
        return Outcome(True)

    def grounded(self, verb: str, slot: int) -> AbstractAction | None:
        """The abstract action that acting on observation slot ``slot`` is (the selector's
        output, :mod:`parl.envs.kitchen.observation` layout): ``pick`` the object in that slot
        from where it rests, or ``place`` the held object at that slot's location; None when the
        slot holds no such thing (a location to pick, an object to place on, nothing held)."""
        if verb == "pick":
            i = slot - len(LOCATIONS)
            if not 0 <= i < len(self.specs) or self.held is not None:
                return None
            where = self.region_of(i)
            if where is None:
                return None
            s = self.specs[i]
            return AbstractAction.of("pick", f"{s.colour} {s.category}", where)
        if verb == "place" and 0 <= slot < len(LOCATIONS) and self.held is not None:
            s = self.specs[self.held]
            return AbstractAction.of("place", f"{s.colour} {s.category}", LOCATIONS[slot])
        return None

    def slot_of(self, action: AbstractAction) -> int | None:
        """The observation slot the oracle grounds ``action`` in (the named object for a pick,
        the named location for a place); None when the object is absent."""
        try:
            i, loc = self.resolve(action)
        except InputError:
            return None
        return len(LOCATIONS) + i if action.verb == "pick" else LOCATIONS.index(loc)

    def candidate_actions(self) -> list[AbstractAction]:
        """The actions naming objects in the scene (pick and place at every location)."""
        return [
            AbstractAction.of(verb, f"{s.colour} {s.category}", loc)
            for s in self.specs
            for verb in ("pick", "place")
            for loc in LOCATIONS
        ]

    def feasible_actions(self, step: int = 0) -> list[AbstractAction]:
        """Every feasible action now (picks of objects where they are; places of the held one)."""
        out = []
        if self.held is None:
            for i, s in enumerate(self.specs):
                loc = self.region_of(i)
                if loc is not None and self._check_pick(i, loc).success:
                    out.append(AbstractAction.of("pick", f"{s.colour} {s.category}", loc))
        else:
            s = self.specs[self.held]
            for loc in LOCATIONS:
                a = AbstractAction.of("place", f"{s.colour} {s.category}", loc)
                if self.check(a, step).success:
                    out.append(a)
        return out

    # ----- geometry --------------------------------------------------------------------------
    def _pose(self, body: int) -> Pose:
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return tuple(pos), tuple(orn)

    def _set_pose(self, body: int, pose: Pose) -> None:
        p.resetBasePositionAndOrientation(body, pose[0], pose[1], physicsClientId=self.client)
        p.resetBaseVelocity(body, (0, 0, 0), (0, 0, 0), physicsClientId=self.client)

    def _set_mass(self, body: int, mass: float) -> None:
        p.changeDynamics(body, -1, mass=mass, physicsClientId=self.client)

    def _aabb(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = p.getAABB(body, -1, physicsClientId=self.client)
        return np.asarray(lo), np.asarray(hi)

    def collides(self, body: int, ignore: tuple[int, ...] = ()) -> bool:
        """Whether ``body`` comes within :data:`CLEARANCE` of any other body."""
        c = self.client
        lo, hi = self._aabb(body)
        near = p.getOverlappingObjects(lo - CLEARANCE, hi + CLEARANCE, physicsClientId=c) or ()
        seen = {body, *ignore}
        for other, _ in near:
            if other in seen:
                continue
            seen.add(other)
            if p.getClosestPoints(body, other, CLEARANCE, physicsClientId=c):
                return True
        return False

    def _grasp_pose(self, obj_pose: Pose, g: Grasp) -> Pose:
        pos, orn = p.multiplyTransforms(obj_pose[0], obj_pose[1], g.pos, g.orn)
        return tuple(pos), tuple(orn)

    def _motion_free(self, i: int, g: Grasp, region: Region) -> bool:
        """Pre-grasp, grasp and retreat of grasp ``g`` on object ``i`` where it is now."""
        body, grip = self.bodies[i], self.gripper
        obj_pose = self._pose(body)
        gpos, gorn = self._grasp_pose(obj_pose, g)
        axis = np.asarray(p.getMatrixFromQuaternion(gorn)).reshape(3, 3)[:, 2]
        try:
            for back in (PREGRASP, 0.0):  # the open fingers must straddle the object
                self._set_pose(grip, (tuple(np.asarray(gpos) - back * axis), gorn))
                if self.collides(grip):
                    return False
            lift = np.array([0.0, 0.0, LIFT])
            for dist in RETREAT:
                off = lift + dist * np.asarray(region.open_dir)
                self._set_pose(grip, (tuple(np.asarray(gpos) + off), gorn))
                self._set_pose(body, (tuple(np.asarray(obj_pose[0]) + off), obj_pose[1]))
                if self.collides(grip, (body,)) or self.collides(body, (grip,)):
                    return False
            return True
        finally:
            self._set_pose(body, obj_pose)
            self._set_pose(grip, (PARK, (0.0, 0.0, 0.0, 1.0)))

    def _free_grasp(self, i: int, region: Region) -> Grasp | None:
        for g in self.specs[i].grasps():
            if self._motion_free(i, g, region):
                return g
        return None

    def _check_pick(self, i: int, loc: str) -> Outcome:
        if self.held is not None:
            return Outcome(False, "already holding an object")
        where = self.region_of(i)
        if where != loc:
            return Outcome(False, f"it is not in the {loc} (it is in the {where})")
        if self._free_grasp(i, self.regions[loc]) is None:
            return Outcome(False, "no collision-free grasp")
        return Outcome(True)

    def _sample_place(
        self, i: int, region: Region, rng: np.random.Generator, tries: int = PLACE_TRIES
    ) -> tuple[Pose, Grasp] | None:
        """A free, graspable pose of object ``i`` in ``region``; leaves ``i`` there if found."""
        spec, body = self.specs[i], self.bodies[i]
        start = self._pose(body)
        z = region.z + DROP
        if region.zmax is not None and spec.height > region.zmax - z - CLEARANCE:
            return None
        cx, cy = region.centre
        for _ in range(tries):
            q = yaw_quat(float(rng.uniform(0, 2 * math.pi)))
            self._set_pose(body, ((cx, cy, z), q))
            lo, hi = self._aabb(body)
            xlo, xhi = region.xmin + (cx - lo[0]), region.xmax - (hi[0] - cx)
            ylo, yhi = region.ymin + (cy - lo[1]), region.ymax - (hi[1] - cy)
            if xlo > xhi or ylo > yhi:
                continue
            pose = ((float(rng.uniform(xlo, xhi)), float(rng.uniform(ylo, yhi)), z), q)
            self._set_pose(body, pose)
            if self.collides(body, (self.gripper,)):
                continue
            g = self._free_grasp(i, region)
            if g is not None:
                return pose, g
        self._set_pose(body, start)
        return None
