"""Kitchen data throughput: states rendered and converted per second, and paper-size build times.

Collects ``--scenes`` scenes of each setting in one process (the collector's own code path,
:func:`parl.data.kitchen_demos.collect_scene`), timing every render + point-cloud conversion, and
projects the time of the paper-size builds (3,920 All-Objects and 3,360 Sink scenes) for 1 and
``--workers`` processes (the parallel speed-up is measured too when ``--workers`` > 1). With
``--compare`` every scene is also collected without the render cache (each camera rendered afresh
at every state, as before the cache), scene by scene in the same process, and the speed-up and
whether both made the same data are reported. Prints JSON.

    nice -n 10 python benchmarks/kitchen_throughput.py --scenes 6 --width 320 --height 240
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import time

import numpy as np

import parl.envs.kitchen.observation as observation
from parl.data.kitchen_demos import KitchenCollectConfig, _worker_world, collect_scene

PAPER_SCENES = {"all-objects": 3920, "sink": 3360}


def run(setting: str, scenes: int, camera: dict, start: int = 0, cache: bool = True) -> dict:
    """Collect ``scenes`` scenes; returns counts and seconds (and the trajectories)."""
    config = KitchenCollectConfig(setting, start + scenes, camera=camera).validated()
    world = _worker_world()
    saved = world.render_cache
    if not cache:
        world.render_cache = None
    timed = {"n": 0, "s": 0.0}
    original = observation.observe

    def observe(*args, **kwargs):
        t = time.perf_counter()
        out = original(*args, **kwargs)
        timed["s"] += time.perf_counter() - t
        timed["n"] += 1
        return out

    observation.observe = observe
    import parl.envs.kitchen as kitchen

    kitchen.observe = observe
    try:
        t0 = time.perf_counter()
        trajs = [t for s in range(start, start + scenes) for t in collect_scene(world, config, s)]
        total = time.perf_counter() - t0
    finally:
        observation.observe = original
        kitchen.observe = original
        world.render_cache = saved
    return {
        "trajectories_": trajs,
        "scenes": scenes,
        "trajectories": len(trajs),
        "stored_states": int(sum(len(t.states) for t in trajs)),
        "rendered_states": timed["n"],
        "render_convert_s": timed["s"],
        "total_s": total,
    }


def _job(args: tuple[str, int, dict, int]) -> dict:
    out = run(*args)
    out.pop("trajectories_")
    return out


def _same(a: list, b: list) -> bool:
    """Whether two collections hold the same trajectories, array for array."""
    keys = ("states", "object_mask", "labels")
    pairs = zip(a, b, strict=True) if len(a) == len(b) else []
    return len(a) == len(b) and all(
        np.array_equal(getattr(x, k), getattr(y, k)) for x, y in pairs for k in keys
    )


def compare(setting: str, scenes: int, camera: dict) -> dict:
    """States/s without and with the render cache, alternating scene by scene."""
    before = {"rendered_states": 0, "total_s": 0.0}
    after = {"rendered_states": 0, "total_s": 0.0}
    same = True
    for s in range(scenes):
        a = run(setting, 1, camera, start=s, cache=False)
        b = run(setting, 1, camera, start=s, cache=True)
        same &= _same(a["trajectories_"], b["trajectories_"])
        for acc, r in ((before, a), (after, b)):
            acc["rendered_states"] += r["rendered_states"]
            acc["total_s"] += r["total_s"]
    for acc in (before, after):
        acc["states_per_s"] = acc["rendered_states"] / acc["total_s"]
        acc["s_per_scene"] = acc["total_s"] / scenes
    return {
        "scenes": scenes,
        "without_cache": before,
        "with_cache": after,
        "speedup": after["states_per_s"] / before["states_per_s"],
        "same_data": bool(same),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--sampling", default="random")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--compare", action="store_true", help="also time it without the cache")
    args = ap.parse_args()
    camera = {"width": args.width, "height": args.height, "sampling": args.sampling}
    out: dict = {"machine": platform.processor() or platform.machine(), "camera": camera}
    hours_1 = 0.0
    for setting in PAPER_SCENES:
        if args.compare:
            out[f"{setting}-compare"] = compare(setting, args.scenes, camera)
        r = run(setting, args.scenes, camera)
        r.pop("trajectories_")
        r["states_per_s"] = r["rendered_states"] / r["total_s"]
        r["render_convert_ms_per_state"] = 1000 * r["render_convert_s"] / r["rendered_states"]
        r["s_per_scene"] = r["total_s"] / r["scenes"]
        r["stored_states_per_scene"] = r["stored_states"] / r["scenes"]
        r["paper_build_h_1_process"] = PAPER_SCENES[setting] * r["s_per_scene"] / 3600
        hours_1 += r["paper_build_h_1_process"]
        out[setting] = r
    out["paper_builds_h_1_process"] = hours_1
    if args.workers > 1:
        jobs = [
            ("all-objects", args.scenes, camera, 1000 + i * args.scenes)
            for i in range(args.workers)
        ]
        t0 = time.perf_counter()
        with mp.get_context("spawn").Pool(args.workers) as pool:
            results = pool.map(_job, jobs)
        wall = time.perf_counter() - t0
        n = sum(r["rendered_states"] for r in results)
        single = out["all-objects"]["states_per_s"]
        out["parallel"] = {
            "workers": args.workers,
            "states_per_s": n / wall,
            "speedup": n / wall / single,
            "paper_builds_h": hours_1 * single / (n / wall),
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
