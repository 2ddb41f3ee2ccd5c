"""Rust planner vs the numpy reference planner vs the raw ONNX calls, on the same searches.

For each fixture bundle (or ``--bundle``) and the same roots and goals: the Rust planner (lazy:
transitions only for survivors), the eager reference planner (every transition), and the raw
onnxruntime calls alone for the batches the Rust planner made, interleaved search by search.
Checks that the plans are equal and prints JSON with times and ratios; ``--sweep`` repeats the
comparison for beam widths 1..64.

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


def raw_calls(model, batches, latent, table, mask, rng) -> float:
    """Seconds of the bare onnxruntime calls of one search's batch sizes (``batches``: the
    feasibility and transition sizes the Rust search used; all-actions calls where the bundle has
    the graph, their size counted in pairs)."""
    feas_sizes, trans_sizes = batches
    every = model.bundle.has_all_actions
    seconds = 0.0
    for n in feas_sizes:
        rows = max(1, n // len(table)) if every else n
        lat = np.repeat(latent[None], rows, axis=0)
        m = None if mask is None else np.repeat(mask[None], rows, axis=0)
        t = time.perf_counter()
        if every:
            model.feasibility_all(lat, m)
        else:
            model.feasibility(lat, table[rng.integers(0, len(table), rows)], m)
        seconds += time.perf_counter() - t
    for n in trans_sizes:
        lat = np.repeat(latent[None], n, axis=0)
        m = None if mask is None else np.repeat(mask[None], n, axis=0)
        t = time.perf_counter()
        model.transition(lat, table[rng.integers(0, len(table), n)], m)
        seconds += time.perf_counter() - t
    return seconds


def compare(path: Path, searches: int, settings: dict, seed: int = 0) -> dict:
    """The three phases on the same searches, interleaved search by search (their order rotating),
    so that a change of load biases none of the ratios."""
    bundle = load_bundle(path)
    planner, model = parl.load(path), OnnxModel(bundle)
    obs, masks = roots(bundle, searches, seed)
    latents = planner.encode(obs, masks)
    rng = np.random.default_rng(seed + 1)
    actions = bundle.schema.actions
    goals = [actions[i] for i in rng.integers(0, len(actions), searches)]
    table = np.asarray(bundle.schema.token_table, dtype=np.int64)
    every = model.feasibility_all if bundle.has_all_actions else None

    wall = {"rust": 0.0, "reference": 0.0, "raw": 0.0}
    rust_model, evaluations, equal, max_score_diff = 0.0, 0, 0, 0.0
    for i in range(searches):
        m = None if masks is None else masks[i]
        goal_mask = bundle.schema.goal_mask(goals[i])
        out: dict = {}

        def rust(i=i, m=m, out=out):
            t = time.perf_counter()
            out["rust"] = planner.plan_batch(
                latents[i : i + 1],
                [goals[i]],
                masks=None if m is None else m[None],
                from_latents=True,
                **settings,
            )[0]
            wall["rust"] += time.perf_counter() - t

        def reference(i=i, m=m, goal_mask=goal_mask, out=out):
            t = time.perf_counter()
            out["reference"] = reference_plan(
                model.feasibility, model.transition, table, latents[i], goal_mask, mask=m,
                feasibility_all=every, **settings,
            )  # fmt: skip
            wall["reference"] += time.perf_counter() - t

        phases = [rust, reference]
        for phase in phases[i % 2 :] + phases[: i % 2]:
            phase()
        p, ref = out["rust"], out["reference"]
        stats = p.stats
        wall["raw"] += raw_calls(
            model,
            (stats["feasibility_batches"], stats["transition_batches"]),
            latents[i],
            table,
            m,
            rng,
        )
        rust_model += stats["model_seconds"]
        evaluations += stats["evaluations"]
        equal += list(p.indices) == ref.actions
        if p.scores:
            diff = float(np.abs(np.subtract(p.scores, ref.scores)).max())
            max_score_diff = max(max_score_diff, diff)
    return {
        "bundle": str(path),
        "actions": len(actions),
        "all_actions_graph": bundle.has_all_actions,
        "searches": searches,
        "settings": settings,
        "plans_equal": f"{equal}/{searches}",
        "max_score_diff": max_score_diff,
        "evaluations_per_search": evaluations / searches,
        "rust_seconds": wall["rust"],
        "rust_model_seconds": rust_model,
        "reference_seconds": wall["reference"],
        "raw_onnx_seconds": wall["raw"],
        "rust_overhead_ratio": wall["rust"] / rust_model,
        "reference_over_rust": wall["reference"] / wall["rust"],
        "rust_over_raw_onnx": wall["rust"] / wall["raw"],
        "rust_evaluations_per_second": evaluations / wall["rust"],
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
