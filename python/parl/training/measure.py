"""Quick measurements of a trained BabyAI bundle: feasibility-graph throughput and a small
closed-loop sanity check (the real success rates come from ``parl eval``).

``python -m parl.training.measure BUNDLE SETTING [--split longer-steps/test] [--tasks 20]``
prints one JSON line.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def feasibility_pairs_per_second(
    bundle: str | Path, batch: int = 256, threads: int = 1, seconds: float = 2.0
) -> float:
    """(latent, action) pairs per second of ``feasibility.onnx`` under onnxruntime."""
    import onnxruntime as ort

    from parl.bundle import load_bundle

    b = load_bundle(bundle)
    so = ort.SessionOptions()
    so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(
        str(Path(bundle) / "feasibility.onnx"), so, providers=["CPUExecutionProvider"]
    )
    rng = np.random.default_rng(0)
    table = np.asarray(b.schema.token_table, np.int64)
    feed = {
        "latent": rng.standard_normal((batch, *b.manifest["latent_shape"])).astype(np.float32),
        "action": table[rng.integers(0, len(table), batch)],
    }
    session.run(None, feed)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        session.run(None, feed)
        n += batch
    return n / (time.perf_counter() - start)


def closed_loop(
    bundle: str | Path, setting: str, options: dict[str, Any], tasks: int = 20, seed: int = 10**7
) -> dict[str, Any]:
    """Plan, execute the first action with the oracle controller, replan; success rate.

    The next plan masks a first action that failed or changed nothing."""
    import parl
    from parl.envs.babyai import execute, goal_action, make

    planner = parl.load(bundle)
    env = make(setting, **options)
    wins, times, failures = 0, [], []
    for t in range(tasks):
        env.reset(seed=seed + t)
        u = env.unwrapped
        goal, failed, steps = goal_action(u), [], 0
        outcome = "step limit"
        for _ in range(12):
            start = time.perf_counter()
            plan = planner.plan(u.last_obs, goal, exclude=failed)
            times.append(time.perf_counter() - start)
            if not plan.found:
                outcome = "no plan"
                break
            before = u.last_obs.copy()
            res = execute(env, plan.actions[0])
            steps += res.steps
            # mask an action that failed, or that changed nothing (pick-up of what is carried)
            unchanged = np.array_equal(before, u.last_obs)
            failed = [plan.actions[0]] if not res.success or unchanged else []
            if u.carrying is u.task.target:
                outcome = "success"
                break
            if res.truncated or steps >= 200:
                break
        wins += outcome == "success"
        if outcome != "success":
            failures.append({"seed": seed + t, "mission": u.mission, "outcome": outcome})
    return {
        "success": wins / tasks,
        "tasks": tasks,
        "plan_ms_median": 1000 * float(np.median(times)) if times else None,
        "plan_ms_p95": 1000 * float(np.percentile(times, 95)) if times else None,
        "failures": failures[:5],
    }


def main(argv: list[str] | None = None) -> None:
    from parl.envs.babyai import split_options

    args = sys.argv[1:] if argv is None else argv
    opts = dict(a[2:].partition("=")[::2] for a in args if a.startswith("--"))
    bundle, setting = [a for a in args if not a.startswith("--")]
    options: dict[str, Any] = {}
    if opts.get("split"):
        options = split_options(*opts["split"].split("/"))
    out = {
        "bundle": bundle,
        "pairs_per_s_b256_1thread": round(feasibility_pairs_per_second(bundle, 256, 1)),
        "pairs_per_s_b24_1thread": round(feasibility_pairs_per_second(bundle, 24, 1)),
        "pairs_per_s_b256_2threads": round(feasibility_pairs_per_second(bundle, 256, 2)),
        "closed_loop": closed_loop(bundle, setting, options, int(opts.get("tasks", 20))),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
