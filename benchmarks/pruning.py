"""What exact pruning saves, on the closed loop of a shipped model.

Every replanning step of every task plans twice on the same state, with pruning (the default)
and without, in alternating order so that load changes bias neither; the episode follows the
pruned plan. Checks the two plans are identical at every step (so successes are too) and writes
the per-step times and their ratios.

    python benchmarks/pruning.py babyai/all-objects --setting all-objects --tasks 500 \
        --out results/planner/pruning-all-objects.json
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import parl
from parl.actions import AbstractAction
from parl.eval.intervals import wilson
from parl.eval.tasks import eval_setting, task_seeds
from parl.planning.closed_loop import run_episode
from parl.planning.sources import BundleSource, Proposal


class BothWays(BundleSource):
    """Plans with and without pruning; proposes the pruned plan, records both times."""

    def __init__(self, planner: parl.Planner) -> None:
        super().__init__(planner)
        self.unpruned = replace(self.settings, prune=False)
        self.steps: list[dict[str, Any]] = []

    def propose(
        self,
        env: Any,
        observation: np.ndarray,
        goal: AbstractAction,
        exclude: Sequence[AbstractAction],
    ) -> Proposal:
        plans, seconds = {}, {}
        order = ("pruned", "unpruned") if len(self.steps) % 2 == 0 else ("unpruned", "pruned")
        for name in order:
            settings = self.settings if name == "pruned" else self.unpruned
            t = time.perf_counter()
            plans[name] = self.planner.plan(
                observation, goal, exclude=list(exclude), settings=settings
            )
            seconds[name] = time.perf_counter() - t
        a, b = plans["pruned"], plans["unpruned"]
        self.steps.append(
            {
                "identical": (a.indices, a.scores) == (b.indices, b.scores),
                "seconds": seconds,
                "transitions": {k: p.stats["transitions"] for k, p in plans.items()},
                "evaluations": {k: p.stats["evaluations"] for k, p in plans.items()},
            }
        )
        return Proposal(a.actions, a.scores, a.score, a.accepted, a.stats["total_seconds"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="shipped model name or bundle directory")
    ap.add_argument("--setting", required=True, help="evaluation setting (parl eval run -s)")
    ap.add_argument("--tasks", type=int, default=500)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    planner = parl.load(args.model)
    source = BothWays(planner)
    column = eval_setting(args.setting)
    env = column.make_env()
    successes = 0
    for seed in tqdm(task_seeds(args.tasks), desc=args.setting):
        successes += run_episode(env, seed, source).success
    steps = source.steps
    pruned = np.array([s["seconds"]["pruned"] for s in steps])
    unpruned = np.array([s["seconds"]["unpruned"] for s in steps])
    lo, hi = wilson(successes, args.tasks)
    report = {
        "model": args.model,
        "setting": args.setting,
        "tasks": args.tasks,
        "search": source.settings.as_dict(),
        "success": successes / args.tasks,
        "success_interval": [lo, hi],
        "steps": len(steps),
        "identical_plans": f"{sum(s['identical'] for s in steps)}/{len(steps)}",
        "median_ms": {"pruned": 1000 * np.median(pruned), "unpruned": 1000 * np.median(unpruned)},
        "speedup_of_medians": float(np.median(unpruned) / np.median(pruned)),
        "speedup_of_totals": float(unpruned.sum() / pruned.sum()),
        "median_step_speedup": float(np.median(unpruned / pruned)),
        "transitions_per_step": {
            k: float(np.mean([s["transitions"][k] for s in steps])) for k in ("pruned", "unpruned")
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    tmp.replace(args.out)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
