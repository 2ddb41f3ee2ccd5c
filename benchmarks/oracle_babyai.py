"""Oracle success (symbolic planner + oracle controller) within 200 steps, per setting and split.

Prints JSON: for each setting and split part, success rate, mean/p99/max low-level steps and the
plan-length histogram over ``--seeds`` seeds (seeds ``--seed`` .. ``--seed + seeds - 1``).
Settings x parts that the options make impossible (Two-Corridors cannot withhold the red key) are
reported with the error instead. Run under ``nice -n 19`` on a shared machine.

    python benchmarks/oracle_babyai.py --seeds 2000 --workers 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

PARTS = {
    "default": {},
    "longer-steps/train": ("longer-steps", "train"),
    "longer-steps/test": ("longer-steps", "test"),
    "novel-combination/train": ("novel-combination", "train"),
    "novel-combination/test": ("novel-combination", "test"),
}


def run_one(args: tuple[str, dict, int, int]) -> dict:
    from parl.envs.babyai import execute, make, shortest_plan

    setting, options, lo, hi = args
    env = make(setting, **options)
    out = []
    for seed in range(lo, hi):
        env.reset(seed=seed)
        plan = shortest_plan(env)
        steps, ok = 0, False
        for action in plan or []:
            res = execute(env, action)
            steps += res.steps
            if not res.success or res.terminated or res.truncated:
                break
        ok = env.carrying is env.task.target and env.step_count <= 200
        out.append((ok, env.step_count, len(plan or [])))
    return {"results": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--settings", nargs="*", default=["key-door", "all-objects", "two-corridors"])
    args = ap.parse_args()

    from parl.envs.babyai import TaskOptions, split_options
    from parl.errors import ParlError

    report = {"seeds": args.seeds, "first_seed": args.seed, "results": []}
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        for setting in args.settings:
            for part, spec in PARTS.items():
                options = split_options(*spec) if spec else {}
                try:
                    TaskOptions.create(setting, **options)
                except ParlError as exc:
                    report["results"].append(
                        {"setting": setting, "part": part, "impossible": str(exc)}
                    )
                    continue
                start = time.perf_counter()
                step = -(-args.seeds // (4 * args.workers))
                jobs = [
                    (setting, options, lo, min(args.seed + args.seeds, lo + step))
                    for lo in range(args.seed, args.seed + args.seeds, step)
                ]
                rows = [r for res in pool.map(run_one, jobs) for r in res["results"]]
                steps = sorted(s for _, s, _ in rows)
                entry = {
                    "setting": setting,
                    "part": part,
                    "options": options,
                    "episodes": len(rows),
                    "success_rate": sum(ok for ok, _, _ in rows) / len(rows),
                    "mean_steps": sum(steps) / len(steps),
                    "p99_steps": steps[int(0.99 * (len(steps) - 1))],
                    "max_steps": steps[-1],
                    "plan_lengths": dict(sorted(Counter(n for _, _, n in rows).items())),
                    "seconds": round(time.perf_counter() - start, 2),
                }
                report["results"].append(entry)
                print(json.dumps(entry), file=sys.stderr)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
