"""Kitchen simulation: geometric feasibility, capacity, stability, placements, the planner."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pybullet")

from parl.actions import AbstractAction as A  # noqa: E402
from parl.envs.kitchen import (  # noqa: E402
    LOCATIONS,
    KitchenLayout,
    KitchenWorld,
    ObjectSpec,
    SceneOptions,
    sample_scene,
    shortest_plan,
)
from parl.envs.kitchen.audit import clearance, inside  # noqa: E402
from parl.envs.kitchen.world import DROP  # noqa: E402


@pytest.fixture(scope="module")
def world():
    w = KitchenWorld()
    yield w
    w.close()


def at(region, dx=0.0, dy=0.0):
    cx, cy = region.centre
    return (cx + dx, cy + dy, region.z + DROP), (0.0, 0.0, 0.0, 1.0)


def pan_in_sink(world: KitchenWorld):
    """A 0.34 x 0.30 sink holding a 0.328 m pan (r = 0.12), a mug on the right counter."""
    lay = replace(
        KitchenLayout.sample(np.random.default_rng(0)), sink_x=0.34, sink_y=0.30, sink_depth=0.18
    )
    r = lay.regions()
    pan = ObjectSpec("pan", "grey", 0, (0.12, 0.05))
    mug = ObjectSpec("mug", "blue", 0, (0.04, 0.09))
    world.build(
        lay, [pan, mug], ["sink", "right-counter"], poses=[at(r["sink"]), at(r["right-counter"])]
    )
    assert world.locations() == ["sink", "right-counter"]


def test_sink_full_of_pan_refuses_a_mug_until_the_pan_is_out(world):
    pan_in_sink(world)
    assert world.execute(A.of("pick", "blue mug", "right-counter")).success
    into_sink = A.of("place", "blue mug", "sink")
    # no collision-free pose in any of 20 independent samplings (40 tries each)
    assert not any(world.check(into_sink, step).success for step in range(20))
    out = world.execute(into_sink, 0)
    assert not out.success and "pose" in out.reason
    assert world.execute(A.of("place", "blue mug", "right-counter"), 1).success
    assert world.execute(A.of("pick", "grey pan", "sink"), 2).success
    assert world.execute(A.of("place", "grey pan", "left-counter"), 3).success
    assert world.execute(A.of("pick", "blue mug", "right-counter"), 4).success
    assert world.check(into_sink, 5).success
    assert world.execute(into_sink, 5).success and world.region_of(1) == "sink"


def test_planner_takes_the_pan_out_first(world):
    pan_in_sink(world)
    plan = shortest_plan(world, A.of("place", "blue mug", "sink"), max_depth=4)
    assert plan is not None and len(plan) == 4
    assert plan[0] == A.of("pick", "grey pan", "sink")
    assert plan[2] == A.of("pick", "blue mug", "right-counter")
    assert world.locations() == ["sink", "right-counter"]  # the search left the world as it was
    for step, action in enumerate(plan):  # and the plan replays
        assert world.execute(action, step).success, action
    assert world.region_of(1) == "sink"


@pytest.mark.parametrize("height, fits", [(0.215, False), (0.23, False), (0.17, True)])
def test_a_bottle_taller_than_the_cabinet_does_not_fit(world, height, fits):
    lay = replace(KitchenLayout.sample(np.random.default_rng(1)), cab_height=0.22)
    r = lay.regions()
    bottle = ObjectSpec("water-bottle", "green", 0, (0.03, height))
    world.build(lay, [bottle], ["right-counter"], poses=[at(r["right-counter"])])
    assert world.execute(A.of("pick", "green water-bottle", "right-counter")).success
    into = A.of("place", "green water-bottle", "cabinet")
    assert any(world.check(into, s).success for s in range(5)) is fits
    assert world.check(A.of("place", "green water-bottle", "left-counter")).success


def random_walk(world: KitchenWorld, rng: np.random.Generator, steps: int):
    """Random feasible actions; yields (place action, object index) after each place."""
    for k in range(steps):
        feasible = world.feasible_actions(k)
        if not feasible:
            return
        a = feasible[int(rng.integers(0, len(feasible)))]
        assert world.execute(a, k).success
        if a.verb == "place":
            yield a, world.find(a.args[0])


def scene(world: KitchenWorld, seed: int, setting: str = "all-objects"):
    rng = np.random.default_rng(seed)
    s = sample_scene(rng, SceneOptions(setting, min_objects=3))
    world.build(s.layout, s.specs, s.locations, seed, rng)
    return rng


def test_after_one_second_of_physics_no_placed_object_moved_more_than_5mm(world):
    moved = []
    for seed in range(12):
        rng = scene(world, seed, "sink" if seed % 2 else "all-objects")
        list(random_walk(world, rng, 6))
        if world.held is not None:  # put the held object down before letting physics run
            for a in world.feasible_actions(6):
                world.execute(a, 6)
                break
        before = [np.asarray(world._pose(b)[0]) for b in world.bodies]
        world.settle(1.0)
        after = [np.asarray(world._pose(b)[0]) for b in world.bodies]
        moved += [float(np.linalg.norm(a - b)) for a, b in zip(after, before, strict=True)]
    assert len(moved) >= 36
    assert max(moved) < 0.005, max(moved)


def placements(world: KitchenWorld, n: int) -> list[tuple[float, bool]]:
    out = []
    seed = 0
    while len(out) < n:
        rng = scene(world, 1000 + seed, "sink" if seed % 2 else "all-objects")
        seed += 1
        for i in range(len(world.bodies)):  # initial placements
            loc = world.region_of(i)
            out.append(
                (clearance(world, world.bodies[i]), loc is not None and inside(world, i, loc))
            )
        for a, i in random_walk(world, rng, 12):
            loc = next(iter(a.args[1]))
            out.append((clearance(world, world.bodies[i]), inside(world, i, loc)))
    return out


def test_500_random_placements_never_intersect_and_stay_inside_their_region(world):
    res = placements(world, 500)
    assert len(res) >= 500
    assert min(c for c, _ in res) >= 0.0009 and all(ok for _, ok in res)


def test_every_category_is_graspable_and_locations_have_room(world):
    picks: dict[str, list[bool]] = {}
    places: dict[str, list[bool]] = {loc: [] for loc in LOCATIONS}
    for seed in range(40):
        scene(world, 2000 + seed)
        snap = world.snapshot()
        for i, s in enumerate(world.specs):
            world.restore(snap)
            ok = world.execute(A.of("pick", s.name, world.region_of(i))).success
            picks.setdefault(s.category, []).append(ok)
            if ok:
                for loc in LOCATIONS:
                    places[loc].append(world.check(A.of("place", s.name, loc)).success)
        world.restore(snap)
    assert all(np.mean(v) >= 0.85 for v in picks.values()), picks
    assert np.mean(places["left-counter"]) > 0.95 and np.mean(places["right-counter"]) > 0.95
    assert all(0.6 < np.mean(v) for v in places.values())


def test_pick_needs_the_right_location_and_a_free_hand(world):
    pan_in_sink(world)
    assert not world.execute(A.of("pick", "grey pan", "cabinet")).success
    assert world.execute(A.of("pick", "grey pan", "sink")).success
    out = world.execute(A.of("pick", "blue mug", "right-counter"))
    assert not out.success and "holding" in out.reason
    out = world.execute(A.of("place", "blue mug", "left-counter"))
    assert not out.success and "not holding" in out.reason
