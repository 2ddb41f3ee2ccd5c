"""The kitchen's "must show" figures, measured independently of the code under test. Prints JSON.

* sink full of a pan: place(mug, sink) over 20 independent samplings, then after the pan is out;
* cabinet: bottles of several heights against a 0.22 m interior;
* stability: the largest displacement of any resting object after 1 s of physics;
* placements: over ``--placements`` random placements (initial and by random trajectories),
  the smallest clearance to any other body and how many lie outside their region;
* point clouds: distance of every point to its body's true surface at the default cameras;
* determinism: the same seed gives identical clouds in another world;
* feasibility rates: pick per category, place per location.

    nice -n 10 python benchmarks/kitchen_checks.py --placements 500
"""

from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import replace

import numpy as np

from parl.actions import AbstractAction as A
from parl.envs.kitchen import (
    LOCATIONS,
    CameraConfig,
    KitchenLayout,
    KitchenWorld,
    ObjectSpec,
    SceneOptions,
    observe,
    sample_scene,
)
from parl.envs.kitchen.audit import clearance, inside, surface_errors
from parl.envs.kitchen.world import DROP


def at(region):
    cx, cy = region.centre
    return (cx, cy, region.z + DROP), (0.0, 0.0, 0.0, 1.0)


def scene(w: KitchenWorld, seed: int, setting: str = "all-objects", n: int = 3):
    rng = np.random.default_rng(seed)
    s = sample_scene(rng, SceneOptions(setting, min_objects=n))
    w.build(s.layout, s.specs, s.locations, seed, rng)
    return rng


def walk(w: KitchenWorld, rng, steps: int):
    for k in range(steps):
        feasible = w.feasible_actions(k)
        if not feasible:
            return
        a = feasible[int(rng.integers(0, len(feasible)))]
        assert w.execute(a, k).success
        if a.verb == "place":
            yield a, w.find(a.args[0])


def sink_pan(w: KitchenWorld) -> dict:
    lay = replace(KitchenLayout.sample(np.random.default_rng(0)), sink_x=0.34, sink_y=0.30)
    r = lay.regions()
    pan = ObjectSpec("pan", "grey", 0, (0.12, 0.05))
    mug = ObjectSpec("mug", "blue", 0, (0.04, 0.09))
    w.build(
        lay, [pan, mug], ["sink", "right-counter"], poses=[at(r["sink"]), at(r["right-counter"])]
    )
    w.execute(A.of("pick", "blue mug", "right-counter"))
    goal = A.of("place", "blue mug", "sink")
    blocked = sum(w.check(goal, s).success for s in range(20))
    w.execute(A.of("place", "blue mug", "right-counter"), 1)
    w.execute(A.of("pick", "grey pan", "sink"), 2)
    w.execute(A.of("place", "grey pan", "left-counter"), 3)
    w.execute(A.of("pick", "blue mug", "right-counter"), 4)
    free = sum(w.check(goal, s).success for s in range(20))
    return {
        "sink_inner_m": [0.34, 0.30],
        "pan_length_m": 2 * 0.12 + 4 * 0.022,
        "mug_into_sink_feasible_of_20_with_pan": blocked,
        "mug_into_sink_feasible_of_20_after_pan_removed": free,
    }


def cabinet(w: KitchenWorld) -> dict:
    lay = replace(KitchenLayout.sample(np.random.default_rng(1)), cab_height=0.22)
    r = lay.regions()
    out = {"cabinet_interior_m": 0.22}
    for h in (0.16, 0.19, 0.21, 0.215, 0.22, 0.23):
        b = ObjectSpec("water-bottle", "green", 0, (0.03, h))
        w.build(lay, [b], ["right-counter"], poses=[at(r["right-counter"])])
        w.execute(A.of("pick", "green water-bottle", "right-counter"))
        into = A.of("place", "green water-bottle", "cabinet")
        out[f"bottle_{h:.3f}_fits"] = any(w.check(into, s).success for s in range(5))
    return out


def stability(w: KitchenWorld, scenes: int) -> dict:
    moved = []
    for seed in range(scenes):
        rng = scene(w, seed, "sink" if seed % 2 else "all-objects")
        list(walk(w, rng, 6))
        if w.held is not None:
            w.execute(w.feasible_actions(6)[0], 6)
        before = np.asarray([w._pose(b)[0] for b in w.bodies])
        w.settle(1.0)
        after = np.asarray([w._pose(b)[0] for b in w.bodies])
        moved += list(np.linalg.norm(after - before, axis=1))
    return {"objects": len(moved), "max_displacement_mm": 1000 * float(max(moved))}


def placements(w: KitchenWorld, n: int) -> dict:
    res, seed = [], 0
    while len(res) < n:
        rng = scene(w, 1000 + seed, "sink" if seed % 2 else "all-objects")
        seed += 1
        for i in range(len(w.bodies)):
            loc = w.region_of(i)
            res.append((clearance(w, w.bodies[i]), loc is not None and inside(w, i, loc)))
        for a, i in walk(w, rng, 12):
            res.append((clearance(w, w.bodies[i]), inside(w, i, next(iter(a.args[1])))))
    c = np.asarray([x for x, _ in res])
    return {
        "placements": len(res),
        "scenes": seed,
        "min_clearance_mm": 1000 * float(c.min()),
        "intersecting": int((c < 0).sum()),
        "outside_region": int(sum(not ok for _, ok in res)),
    }


def clouds(w: KitchenWorld, scenes: int) -> dict:
    errs, pixels = [], []
    for seed in range(scenes):
        scene(w, 500 + seed, "sink" if seed % 2 else "all-objects", 4)
        obs = observe(w, CameraConfig(), np.random.default_rng(seed))
        errs.append(surface_errors(w, obs))
        pixels += list(obs.pixels[5 : 5 + len(w.bodies)])
    e = np.concatenate(errs)
    px = np.asarray(pixels)
    return {
        "camera": "6 x 320x240",
        "points": len(e),
        "max_error_mm": 1000 * float(e.max()),
        "p99_error_mm": 1000 * float(np.percentile(e, 99)),
        "object_pixels_median": float(np.median(px)),
        "objects_under_512_pixels": float(np.mean(px < 512)),
    }


def determinism() -> dict:
    def digest(w):
        scene(w, 42, "sink")
        pts = observe(w, CameraConfig(), np.random.default_rng(5)).points
        return hashlib.sha256(pts.tobytes()).hexdigest()

    a, b = KitchenWorld(), KitchenWorld()
    first = digest(a)
    scene(a, 3)
    return {"seed_42_sha256": first, "same_in_another_world": digest(b) == first == digest(a)}


def rates(w: KitchenWorld, scenes: int) -> dict:
    picks: dict[str, list[bool]] = {}
    places: dict[str, list[bool]] = {loc: [] for loc in LOCATIONS}
    for seed in range(scenes):
        scene(w, 2000 + seed)
        snap = w.snapshot()
        for i, s in enumerate(w.specs):
            w.restore(snap)
            ok = w.execute(A.of("pick", s.name, w.region_of(i))).success
            picks.setdefault(s.category, []).append(ok)
            if ok:
                for loc in LOCATIONS:
                    places[loc].append(w.check(A.of("place", s.name, loc)).success)
        w.restore(snap)
    return {
        "pick_feasible": {k: round(float(np.mean(v)), 3) for k, v in sorted(picks.items())},
        "place_feasible": {k: round(float(np.mean(v)), 3) for k, v in places.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--placements", type=int, default=500)
    ap.add_argument("--scenes", type=int, default=30)
    args = ap.parse_args()
    w = KitchenWorld()
    out = {
        "sink_pan": sink_pan(w),
        "cabinet": cabinet(w),
        "stability_1s": stability(w, args.scenes),
        "placements": placements(w, args.placements),
        "point_clouds": clouds(w, 5),
        "determinism": determinism(),
        "feasibility": rates(w, 100),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
