"""Search-settings sweeps: success and planning time of a bundle over a grid of settings.

Sweeps run on *validation* tasks (seeds from :data:`~parl.eval.tasks.VALIDATION_SEED`, disjoint
from the test seeds and from training collections), so that the settings chosen for the test run
are not tuned on the test tasks themselves. A grid axis left out keeps the bundle's stored value.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

from parl.eval.harness import (
    evaluate_setting,
    open_planner,
    search_record,
    search_settings,
)
from parl.eval.intervals import interval_text, rate_text
from parl.eval.tasks import VALIDATION_SEED
from parl.planning.sources import BundleSource


def sweep(
    bundle_dir: str | Path,
    setting: str,
    *,
    beams: list[int] | None = None,
    horizons: list[int] | None = None,
    thresholds: list[float] | None = None,
    floors: list[float] | None = None,
    num_tasks: int = 50,
    seed: int = VALIDATION_SEED,
    threads: int | None = None,
    dedupe: bool | None = None,
    distinct_actions: bool | None = None,
    transition_batch: int | None = None,
    replan: bool = True,
    revisit_mask: bool = True,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """One row per (beam, horizon, threshold, first-action floor): success rate and interval,
    shares, planning ms.

    ``None`` (an axis, ``dedupe``, ``distinct_actions``, ``transition_batch``, ``threads``): the
    bundle's stored value.
    ``revisit_mask``: the closed loop's revisit masks (see :mod:`parl.planning.closed_loop`).
    """
    from parl.bundle import load_bundle
    from parl.eval.tasks import check_disjoint, eval_setting, task_seeds

    eval_setting(setting)
    check_disjoint(load_bundle(bundle_dir).manifest, task_seeds(num_tasks, seed))
    planner = open_planner(bundle_dir, threads)
    rows = []
    for beam, horizon, threshold, floor in itertools.product(
        beams or [None], horizons or [None], thresholds or [None], floors or [None]
    ):
        search = search_settings(
            planner,
            beam_width=beam,
            horizon=horizon,
            accept_threshold=threshold,
            first_action_floor=floor,
            dedupe=dedupe,
            distinct_actions=distinct_actions,
            transition_batch=transition_batch,
        )
        result = evaluate_setting(
            setting,
            BundleSource(planner, search),
            num_tasks=num_tasks,
            seed=seed,
            replan=replan,
            revisit_mask=revisit_mask,
            progress=progress,
        )
        s = result.summary()
        keys = ("tasks", "success_rate", "success_ci", "failure_kinds", "mean_replans")
        shares = ("repeated_action_share", "infeasible_share", "unaccepted_share")
        rows.append(
            {
                "setting": setting,
                "replan": replan,
                "revisit_mask": result.revisit_mask,
                **search_record(planner, search),
                **{k: s[k] for k in keys + shares},
                "median_ms": s["planning_time"]["median_ms"],
                "p95_ms": s["planning_time"]["p95_ms"],
            }
        )
    return rows


def sweep_markdown(rows: list[dict[str, Any]]) -> str:
    """The sweep as a Markdown table (rates with three decimals, 95% Wilson intervals)."""
    head = (
        "| Setting | Beam | Horizon | Threshold | Dedupe | Distinct | Floor | Tasks | Success"
        " | 95% CI | Failures"
        " | Repeated-action first plans | Infeasible executed | Unaccepted plans"
        " | Plan ms median | p95 |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        kinds = ", ".join(f"{k} {v}" for k, v in r["failure_kinds"].items() if v) or "–"
        lines.append(
            f"| {r['setting']} | {r['beam_width']} | {r['horizon']} | {r['accept_threshold']}"
            f" | {'yes' if r['dedupe'] else 'no'}"
            f" | {'yes' if r['distinct_actions'] else 'no'}"
            f" | {r['first_action_floor']} | {r['tasks']}"
            f" | {rate_text(r['success_rate'])} | {interval_text(r['success_ci'])} | {kinds}"
            f" | {rate_text(r['repeated_action_share'])} | {rate_text(r['infeasible_share'])}"
            f" | {rate_text(r['unaccepted_share'])}"
            f" | {r['median_ms']:.1f} | {r['p95_ms']:.1f} |"
        )
    return "\n".join(lines)
