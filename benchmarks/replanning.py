"""How fast the shipped planner replans, against the planner without its two speed-ups.

Every replanning step of every task plans three ways on the same state, in rotating order so that
load changes bias none of them; the episode follows the default plan:

* ``default``: the bundle as shipped, with exact pruning and the all-actions feasibility graph;
* ``per_pair``: pruning, but feasibility scored pair by pair (a format-1 copy of the bundle);
* ``baseline``: per pair and without pruning (the planner before both).

Checks that all three make the same plan at every step (so the successes are the same too) and
writes the per-step times and ratios as JSON: ``wall_over_model`` is the Python call's wall time
over the time inside model calls, ``search_over_model`` the Rust search's own (encoding included).

    python benchmarks/replanning.py babyai/all-objects --setting all-objects --tasks 500 \
        --out results/planner/replanning-all-objects.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import parl
from parl.actions import AbstractAction
from parl.bundle import FORMATS, load_bundle, write_json
from parl.eval.intervals import wilson
from parl.eval.tasks import eval_setting, task_seeds
from parl.planning.closed_loop import run_episode
from parl.planning.sources import Proposal

VARIANTS = ("default", "per_pair", "baseline")


def format_1_copy(bundle: Path, out: Path) -> Path:
    """``bundle`` without its all-actions graph, as a format-1 bundle in ``out``."""
    b = load_bundle(bundle)
    shutil.copytree(b.path, out, ignore=shutil.ignore_patterns("feasibility_all.onnx"))
    manifest = dict(b.manifest)
    manifest["format"] = FORMATS[0]
    manifest["graphs"] = {k: v for k, v in manifest["graphs"].items() if k != "feasibility_all"}
    write_json(out / "manifest.json", manifest)
    return out


class ThreeWays:
    """Plans each state three ways (see the module doc); proposes the default plan."""

    def __init__(self, model: str, scratch: Path) -> None:
        shipped = parl.load(model)
        pairs = parl.load(format_1_copy(shipped.bundle.path, scratch / "format-1"))
        self.schema = shipped.schema
        self.settings = shipped.settings
        self.runs = {
            "default": (shipped, shipped.settings),
            "per_pair": (pairs, shipped.settings),
            "baseline": (pairs, replace(shipped.settings, prune=False)),
        }
        self.steps: list[dict[str, Any]] = []

    def propose(
        self,
        env: Any,
        observation: np.ndarray,
        goal: AbstractAction,
        exclude: Sequence[AbstractAction],
    ) -> Proposal:
        k = len(self.steps) % len(VARIANTS)
        plans, seconds = {}, {}
        for name in VARIANTS[k:] + VARIANTS[:k]:
            planner, settings = self.runs[name]
            t = time.perf_counter()
            plans[name] = planner.plan(observation, goal, exclude=list(exclude), settings=settings)
            seconds[name] = time.perf_counter() - t
        p = plans["default"]
        self.steps.append(
            {
                "identical": {n: plans[n].indices == p.indices for n in VARIANTS[1:]},
                "seconds": seconds,
                "model_seconds": {n: q.stats["model_seconds"] for n, q in plans.items()},
                "search_seconds": {n: q.stats["total_seconds"] for n, q in plans.items()},
                "transitions": {n: q.stats["transitions"] for n, q in plans.items()},
            }
        )
        return Proposal(p.actions, p.scores, p.score, p.accepted, p.stats["total_seconds"])


def summary(source: ThreeWays, successes: int, tasks: int, args: argparse.Namespace) -> dict:
    steps = source.steps
    sec = {n: np.array([s["seconds"][n] for s in steps]) for n in VARIANTS}
    model = {n: np.array([s["model_seconds"][n] for s in steps]) for n in VARIANTS}
    lo, hi = wilson(successes, tasks)
    return {
        "model": args.model,
        "setting": args.setting,
        "tasks": tasks,
        "search": source.settings.as_dict(),
        "success": successes / tasks,
        "success_interval": [lo, hi],
        "steps": len(steps),
        "identical_plans": {
            n: f"{sum(s['identical'][n] for s in steps)}/{len(steps)}" for n in VARIANTS[1:]
        },
        "median_ms": {n: 1000 * float(np.median(sec[n])) for n in VARIANTS},
        "total_s": {n: float(sec[n].sum()) for n in VARIANTS},
        "speedup_over_baseline": {
            n: float(sec["baseline"].sum() / sec[n].sum()) for n in VARIANTS[:2]
        },
        "median_speedup_over_baseline": {
            n: float(np.median(sec["baseline"] / sec[n])) for n in VARIANTS[:2]
        },
        "wall_over_model": {n: float(sec[n].sum() / model[n].sum()) for n in VARIANTS},
        "search_over_model": {
            n: float(sum(s["search_seconds"][n] for s in steps) / model[n].sum()) for n in VARIANTS
        },
        "transitions_per_step": {
            n: float(np.mean([s["transitions"][n] for s in steps])) for n in VARIANTS
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="shipped model name or bundle directory")
    ap.add_argument("--setting", required=True, help="evaluation setting (parl eval run -s)")
    ap.add_argument("--tasks", type=int, default=500)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="parl-replanning-") as scratch:
        source = ThreeWays(args.model, Path(scratch))
        env = eval_setting(args.setting).make_env()
        successes = 0
        for seed in tqdm(task_seeds(args.tasks), desc=args.setting):
            successes += run_episode(env, seed, source).success
    report = summary(source, successes, args.tasks, args)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, report)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
