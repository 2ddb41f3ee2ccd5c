"""Rust planner vs the numpy reference planner vs the raw ONNX calls, on the same searches.

For each fixture bundle (or ``--bundle``) and the same roots and goals: the Rust planner (lazy:
transitions only for survivors), the eager reference planner (every transition), and the raw
onnxruntime calls alone for the batches the Rust planner made. Checks that the plans are equal and
prints JSON with times and ratios; ``--sweep`` repeats the comparison for beam widths 1..64.

    python benchmarks/planner.py                 # fixture bundles, beam 32, horizon 6
    python benchmarks/planner.py --bundle DIR --searches 50 --sweep
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import parl
from parl.bundle import load_bundle
from parl.planning.onnx_model import OnnxModel
from parl.planning.reference import reference_plan

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "fixtures"))


def roots(bundle, n: int, seed: int):
    rng = np.random.default_rng(seed)
    if bundle.num_objects:
        obs = rng.normal(size=(n, *bundle.observation_shape)).astype(np.float32)
        masks = np.arange(bundle.num_objects)[None] < rng.integers(
            2, bundle.num_objects + 1, (n, 1)
        )
        return obs, masks
    return rng.integers(0, 6, size=(n, *bundle.observation_shape)).astype(np.float32), None


def compare(path: Path, searches: int, settings: dict, seed: int = 0) -> dict:
    bundle = load_bundle(path)
    planner, model = parl.load(path), OnnxModel(bundle)
    obs, masks = roots(bundle, searches, seed)
    latents = planner.encode(obs, masks)
    rng = np.random.default_rng(seed + 1)
    actions = bundle.schema.actions
    goals = [actions[i] for i in rng.integers(0, len(actions), searches)]
    table = np.asarray(bundle.schema.token_table, dtype=np.int64)

    rust_wall = rust_model = 0.0
    rust_plans, batches = [], []
    for i in range(searches):
        m = None if masks is None else masks[i]
        p = planner.plan_batch(
            latents[i : i + 1],
            [goals[i]],
            masks=None if m is None else m[None],
            from_latents=True,
            **settings,
        )[0]
        rust_wall += p.stats["total_seconds"]
        rust_model += p.stats["model_seconds"]
        rust_plans.append(p)
        batches.append((p.stats["feasibility_batches"], p.stats["transition_batches"]))

    ref_wall, equal, max_score_diff = 0.0, 0, 0.0
    for i, p in enumerate(rust_plans):
        m = None if masks is None else masks[i]
        goal = bundle.schema.goal_mask(goals[i])
        t = time.perf_counter()
        ref = reference_plan(
            model.feasibility, model.transition, table, latents[i], goal, mask=m, **settings
        )
        ref_wall += time.perf_counter() - t
        equal += list(p.indices) == ref.actions
        if p.scores:
            max_score_diff = max(
                max_score_diff, float(np.abs(np.subtract(p.scores, ref.scores)).max())
            )

    raw = 0.0
    for i, (feas_sizes, trans_sizes) in enumerate(batches):
        for sizes, fn in ((feas_sizes, model.feasibility), (trans_sizes, model.transition)):
            for n in sizes:
                lat = np.repeat(latents[i : i + 1], n, axis=0)
                act = table[rng.integers(0, len(table), n)]
                m = None if masks is None else np.repeat(masks[i : i + 1], n, axis=0)
                t = time.perf_counter()
                fn(lat, act, m)
                raw += time.perf_counter() - t
    return {
        "bundle": str(path),
        "actions": len(actions),
        "searches": searches,
        "settings": settings,
        "plans_equal": f"{equal}/{searches}",
        "max_score_diff": max_score_diff,
        "evaluations_per_search": sum(p.stats["evaluations"] for p in rust_plans) / searches,
        "rust_seconds": rust_wall,
        "rust_model_seconds": rust_model,
        "reference_seconds": ref_wall,
        "raw_onnx_seconds": raw,
        "rust_overhead_ratio": rust_wall / rust_model,
        "reference_over_rust": ref_wall / rust_wall,
        "rust_over_raw_onnx": rust_wall / raw,
        "rust_evaluations_per_second": sum(p.stats["evaluations"] for p in rust_plans) / rust_wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundle", type=Path, action="append", help="bundle directory (repeatable)")
    ap.add_argument("--searches", type=int, default=50)
    ap.add_argument("--beam", type=int, default=32)
    ap.add_argument("--horizon", type=int, default=6)
    ap.add_argument("--sweep", action="store_true", help="also compare beam widths 1..64")
    ap.add_argument("--sweep-searches", type=int, default=10)
    args = ap.parse_args()
    paths = args.bundle
    if not paths:
        import make_bundles

        out = Path(tempfile.mkdtemp(prefix="parl-bench-"))
        paths = [make_bundles.make_grid(out), make_bundles.make_object(out)]
    base = {"horizon": args.horizon, "max_batch": 256, "accept_threshold": 0.5, "exhaustive": True}
    report = {"main": [compare(p, args.searches, {**base, "beam_width": args.beam}) for p in paths]}
    if args.sweep:
        report["sweep"] = [
            {
                k: r[k]
                for k in (
                    "bundle",
                    "settings",
                    "plans_equal",
                    "reference_over_rust",
                    "rust_overhead_ratio",
                )
            }
            for p in paths
            for w in (1, 2, 4, 8, 16, 32, 64)
            for r in [compare(p, args.sweep_searches, {**base, "beam_width": w}, seed=w)]
        ]
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
