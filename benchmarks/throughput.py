"""Closed-loop throughput: episodes per second of the one-by-one loop against ``--envs N``.

The test tasks are cut in two halves, each run both ways in the order A B | B A (one by one,
then side by side, then the reverse on the second half), so that a change of load biases
neither; checks that both ways give the same episodes and writes the figures as JSON.

    python benchmarks/throughput.py babyai/key-door --setting key-door --envs 64 \
        --out results/planner/throughput-key-door.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import parl
from parl.bundle import write_json
from parl.eval.intervals import wilson
from parl.eval.tasks import eval_setting, task_seeds
from parl.planning.closed_loop import Episode, run_episode, run_episodes
from parl.planning.sources import BundleSource


def trace(e: Episode) -> tuple:
    return (e.seed, e.success, tuple((s.action, s.feasible) for s in e.trace))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="shipped model name or bundle directory")
    ap.add_argument("--setting", required=True)
    ap.add_argument("--tasks", type=int, default=500)
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    source = BundleSource(parl.load(args.model))
    spec = eval_setting(args.setting)
    seeds = task_seeds(args.tasks)
    halves = [seeds[: len(seeds) // 2], seeds[len(seeds) // 2 :]]
    one_env = spec.make_env()
    pool = [spec.make_env() for _ in range(args.envs)]
    seconds = {"one_by_one": 0.0, "side_by_side": 0.0}
    episodes: dict[str, list[Episode]] = {"one_by_one": [], "side_by_side": []}

    def one_by_one(part: list[int]) -> None:
        t = time.perf_counter()
        episodes["one_by_one"] += [run_episode(one_env, s, source) for s in part]
        seconds["one_by_one"] += time.perf_counter() - t

    def side_by_side(part: list[int]) -> None:
        t = time.perf_counter()
        episodes["side_by_side"] += run_episodes(pool, part, source)
        seconds["side_by_side"] += time.perf_counter() - t

    for i, part in enumerate(halves):
        for run in (one_by_one, side_by_side) if i == 0 else (side_by_side, one_by_one):
            run(part)
            print(f"{run.__name__}: {len(part)} tasks, {seconds[run.__name__]:.1f} s so far")
    key = {k: sorted(map(trace, v)) for k, v in episodes.items()}
    successes = sum(e.success for e in episodes["one_by_one"])
    report = {
        "model": args.model,
        "setting": args.setting,
        "tasks": args.tasks,
        "envs": args.envs,
        "search": source.settings.as_dict(),
        "same_episodes": key["one_by_one"] == key["side_by_side"],
        "success": successes / args.tasks,
        "success_interval": list(wilson(successes, args.tasks)),
        "seconds": seconds,
        "episodes_per_second": {k: args.tasks / v for k, v in seconds.items()},
        "speedup": seconds["one_by_one"] / seconds["side_by_side"],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, report)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
