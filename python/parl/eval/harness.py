"""Success rates over test tasks: one setting with any plan source, or a bundle over settings."""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from parl.bundle import Bundle, load_bundle
from parl.errors import BundleError
from parl.eval.tasks import (
    DEFAULT_TASKS,
    TEST_SEED,
    EvalSetting,
    check_disjoint,
    eval_setting,
    task_seeds,
)
from parl.planner import SearchSettings
from parl.planning.closed_loop import FAILURE_KINDS, MAX_ABSTRACT_ACTIONS, Episode, run_episode
from parl.planning.sources import BundleSource, PlanSource


def _ms(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median_ms": None, "p95_ms": None, "mean_ms": None, "count": 0}
    a = 1000.0 * np.asarray(values, dtype=np.float64)
    return {
        "median_ms": float(np.median(a)),
        "p95_ms": float(np.percentile(a, 95)),
        "mean_ms": float(a.mean()),
        "count": len(values),
    }


@dataclass
class SettingResult:
    """The episodes of one evaluated setting and how they were produced."""

    setting: EvalSetting
    episodes: list[Episode]
    source: str
    search: dict[str, Any] = field(default_factory=dict)
    seed: int = TEST_SEED
    seconds: float = 0.0

    def summary(self) -> dict[str, Any]:
        """Success rate, failure kinds, steps, replans and planning times (ms)."""
        eps = self.episodes
        n = len(eps)
        wins = [e for e in eps if e.success]
        steps = [s for e in eps for s in e.trace]
        ref = [s for s in steps if "reference_seconds" in s.info]
        kinds = {k: sum(e.failure == k for e in eps) for k in FAILURE_KINDS}
        return {
            "tasks": n,
            "successes": len(wins),
            "success_rate": len(wins) / n if n else 0.0,
            "paper": self.setting.paper,
            "failure_kinds": kinds,
            "mean_steps_success": float(np.mean([e.steps for e in wins])) if wins else None,
            "mean_replans": float(np.mean([e.replans for e in eps])) if eps else 0.0,
            "infeasible_executions": sum(
                not s.feasible for s in steps if s.action and not s.cut_off
            ),
            "infeasible_reasons": dict(
                Counter(s.reason for s in steps if s.action and not s.feasible and not s.cut_off)
            ),
            "planning_steps": len(steps),
            "planning_time": _ms([s.seconds for s in steps]),
            "planning_wall_time": _ms([s.info["wall_seconds"] for s in steps if s.info]),
            "reference_time": _ms([s.info["reference_seconds"] for s in ref]),
            "reference_identical": sum(bool(s.info["identical"]) for s in ref),
            "reference_compared": len(ref),
        }

    def to_json(self) -> dict[str, Any]:
        s = self.setting
        return {
            "setting": s.name,
            "env": s.setting,
            "split": s.split,
            "title": s.title,
            "options": s.options(),
            "source": self.source,
            "search": self.search,
            "seed": self.seed,
            "seconds": self.seconds,
            "summary": self.summary(),
            "episodes": [e.to_json() for e in self.episodes],
        }


def evaluate_setting(
    setting: EvalSetting | str,
    source: PlanSource,
    *,
    num_tasks: int = DEFAULT_TASKS,
    seed: int = TEST_SEED,
    source_name: str = "",
    search: dict[str, Any] | None = None,
    reference_tasks: int | None = None,
    max_actions: int = MAX_ABSTRACT_ACTIONS,
    progress: bool = True,
) -> SettingResult:
    """Run ``num_tasks`` test tasks (seeds ``seed + i``) of ``setting`` in closed loop.

    With a :class:`BundleSource` that checks the reference planner, ``reference_tasks`` limits
    that check to the first tasks (``None``: all).
    """
    spec = eval_setting(setting) if isinstance(setting, str) else setting
    env = spec.make_env()
    episodes: list[Episode] = []
    start = time.perf_counter()
    wants_reference = getattr(source, "reference", False)
    bar = tqdm(task_seeds(num_tasks, seed), desc=spec.name, unit="task", disable=not progress)
    for i, s in enumerate(bar):
        if wants_reference:
            source.reference = reference_tasks is None or i < reference_tasks  # type: ignore[attr-defined]
        episodes.append(run_episode(env, s, source, max_actions=max_actions))
        bar.set_postfix(success=f"{sum(e.success for e in episodes) / len(episodes):.2f}")
    if wants_reference:
        source.reference = True  # type: ignore[attr-defined]
    return SettingResult(
        spec,
        episodes,
        source_name or type(source).__name__,
        search or {},
        seed,
        time.perf_counter() - start,
    )


def check_bundle(bundle: Bundle) -> None:
    """Raise :class:`BundleError` unless ``bundle`` can drive the BabyAI envs."""
    from parl.envs.babyai import OBS_SHAPE, SCHEMA

    if bundle.domain != "babyai":
        raise BundleError(
            f"{bundle.path} is a {bundle.domain!r} bundle; parl eval runs BabyAI tasks and needs"
            " a bundle of domain 'babyai'"
        )
    if tuple(bundle.observation_shape) != tuple(OBS_SHAPE):
        raise BundleError(
            f"{bundle.path} takes observations of shape {list(bundle.observation_shape)}; the"
            f" BabyAI envs give {list(OBS_SHAPE)}"
        )
    unknown = [str(a) for a in bundle.schema.actions if a not in SCHEMA.action_index]
    if unknown:
        raise BundleError(
            f"{bundle.path} plans with actions the BabyAI controller cannot execute: {unknown[:5]}"
        )


def evaluate_bundle(
    bundle_dir: str | Path,
    settings: list[str],
    *,
    num_tasks: int = DEFAULT_TASKS,
    seed: int = TEST_SEED,
    search: SearchSettings | None = None,
    reference: bool = False,
    reference_tasks: int | None = None,
    threads: int = 1,
    progress: bool = True,
) -> list[SettingResult]:
    """Evaluate one BabyAI bundle on each named setting (see :data:`EVAL_SETTINGS`)."""
    import parl

    bundle = load_bundle(bundle_dir)
    check_bundle(bundle)
    seeds = task_seeds(num_tasks, seed)
    check_disjoint(bundle.manifest, seeds)
    specs = [eval_setting(s) for s in settings]
    search = search or SearchSettings()
    planner = parl.load(bundle_dir, threads=threads, settings=search)
    source = BundleSource(planner, search, reference=reference, threads=threads)
    meta = {**search.as_dict(), "threads": threads}
    return [
        evaluate_setting(
            spec,
            source,
            num_tasks=num_tasks,
            seed=seed,
            source_name=f"bundle {Path(bundle_dir)}",
            search=meta,
            reference_tasks=reference_tasks,
            progress=progress,
        )
        for spec in specs
    ]
