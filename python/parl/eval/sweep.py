"""Search-settings sweeps: success and planning time of a bundle over a grid of settings.

Sweeps run on *validation* tasks (seeds from :data:`VALIDATION_SEED`, disjoint from the test
seeds and from training collections), so that the settings chosen for the test run are not tuned
on the test tasks themselves.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

from parl.eval.harness import evaluate_setting
from parl.planner import SearchSettings
from parl.planning.sources import BundleSource

VALIDATION_SEED = 1_100_000


def sweep(
    bundle_dir: str | Path,
    setting: str,
    *,
    beams: list[int],
    horizons: list[int],
    thresholds: list[float],
    num_tasks: int = 50,
    seed: int = VALIDATION_SEED,
    threads: int = 1,
    dedupe: bool = False,
    transition_batch: int = SearchSettings.transition_batch,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """One row per (beam, horizon, threshold): success rate, failure kinds, planning ms."""
    import parl
    from parl.bundle import load_bundle
    from parl.eval.harness import check_bundle
    from parl.eval.tasks import check_disjoint, task_seeds

    check_bundle(load_bundle(bundle_dir))
    check_disjoint(load_bundle(bundle_dir).manifest, task_seeds(num_tasks, seed))
    planner = parl.load(bundle_dir, threads=threads)
    rows = []
    for beam, horizon, threshold in itertools.product(beams, horizons, thresholds):
        search = SearchSettings(
            beam_width=beam,
            horizon=horizon,
            accept_threshold=threshold,
            dedupe=dedupe,
            transition_batch=transition_batch,
        )
        result = evaluate_setting(
            setting,
            BundleSource(planner, search),
            num_tasks=num_tasks,
            seed=seed,
            progress=progress,
        )
        s = result.summary()
        rows.append(
            {
                "setting": setting,
                "beam_width": beam,
                "horizon": horizon,
                "accept_threshold": threshold,
                "dedupe": dedupe,
                "transition_batch": transition_batch,
                "threads": threads,
                "tasks": s["tasks"],
                "success_rate": s["success_rate"],
                "failure_kinds": s["failure_kinds"],
                "median_ms": s["planning_time"]["median_ms"],
                "p95_ms": s["planning_time"]["p95_ms"],
                "mean_replans": s["mean_replans"],
            }
        )
    return rows


def sweep_markdown(rows: list[dict[str, Any]]) -> str:
    """The sweep as a Markdown table."""
    head = (
        "| Setting | Beam | Horizon | Threshold | Tasks | Success | Failures"
        " | Plan ms median | p95 |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        kinds = ", ".join(f"{k} {v}" for k, v in r["failure_kinds"].items() if v) or "–"
        lines.append(
            f"| {r['setting']} | {r['beam_width']} | {r['horizon']} | {r['accept_threshold']}"
            f" | {r['tasks']} | {r['success_rate']:.2f} | {kinds} | {r['median_ms']:.1f}"
            f" | {r['p95_ms']:.1f} |"
        )
    return "\n".join(lines)
