"""Success rates over test tasks: one setting with any plan source, or a bundle over settings.

Every run, with replanning or without (open loop), reports the success rate with its 95% Wilson
interval and three shares that say whether plans hold on their own: first plans that repeat an
abstract action, executed actions that were infeasible, and plans scoring below the accept
threshold. A bundle plans with the search settings and threads it stores unless told otherwise.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from parl.bundle import Bundle, load_bundle
from parl.errors import BundleError, InputError
from parl.eval.intervals import wilson
from parl.eval.tasks import (
    DEFAULT_TASKS,
    TEST_SEED,
    EvalSetting,
    check_disjoint,
    eval_setting,
    task_seeds,
)
from parl.planner import Planner, SearchSettings
from parl.planning.closed_loop import (
    FAILURE_KINDS,
    MAX_ABSTRACT_ACTIONS,
    Episode,
    Executor,
    run_episode,
    run_episodes,
)
from parl.planning.sources import BundleSource, PlanSource

MODES = {True: "closed loop", False: "open loop"}
"""The ``mode`` recorded in a results file, by ``replan``."""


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


def repeats_an_action(plan: Sequence[str]) -> bool:
    """Whether ``plan`` contains the same abstract action twice (anywhere, not only in a row)."""
    return len(set(plan)) < len(plan)


def _share(count: int, total: int) -> float | None:
    return round(count / total, 3) if total else None


def summarise(episodes: list[Episode], paper: float | None) -> dict[str, Any]:
    """Success rate with its Wilson interval, failure kinds, the shares, steps, replans, times.

    ``repeated_action_share``: of the episodes whose first search found a plan, those whose plan
    repeats an action; ``infeasible_share``: of the executed actions (not cut off by the step
    limit), those the environment could not execute; ``unaccepted_share``: of the searches that
    found a plan, those scoring below the accept threshold. ``step_time``: a replanning step's
    planning plus the execution of its action (the controller's or the learned policy's primitive
    steps, env steps included). Rates carry three decimals.
    """
    n = len(episodes)
    wins = [e for e in episodes if e.success]
    steps = [s for e in episodes for s in e.trace]
    planned = [s for s in steps if s.planned]
    found = [s for s in planned if s.plan]
    executed = [s for s in steps if s.action and not s.cut_off]
    infeasible = [s for s in executed if not s.feasible]
    firsts = [e.trace[0].plan for e in episodes if e.trace and e.trace[0].plan]
    repeated = sum(repeats_an_action(p) for p in firsts)
    unaccepted = sum(not s.accepted for s in found)
    ref = [s for s in planned if "reference_seconds" in s.info]
    lo, hi = wilson(len(wins), n) if n else (0.0, 0.0)
    return {
        "tasks": n,
        "successes": len(wins),
        "success_rate": round(len(wins) / n, 3) if n else 0.0,
        "success_ci": [round(lo, 3), round(hi, 3)],
        "paper": paper,
        "failure_kinds": {k: sum(e.failure == k for e in episodes) for k in FAILURE_KINDS},
        "first_plans": len(firsts),
        "repeated_action_plans": repeated,
        "repeated_action_share": _share(repeated, len(firsts)),
        "executed_actions": len(executed),
        "infeasible_executions": len(infeasible),
        "infeasible_share": _share(len(infeasible), len(executed)),
        "infeasible_reasons": dict(Counter(s.reason for s in infeasible)),
        "found_plans": len(found),
        "unaccepted_plans": unaccepted,
        "unaccepted_share": _share(unaccepted, len(found)),
        "mean_steps_success": float(np.mean([e.steps for e in wins])) if wins else None,
        "mean_replans": float(np.mean([e.replans for e in episodes])) if episodes else 0.0,
        "planning_steps": len(planned),
        "planning_time": _ms([s.seconds for s in planned]),
        "execution_time": _ms([s.execution_seconds for s in executed]),
        "step_time": _ms([s.seconds + s.execution_seconds for s in executed if s.planned]),
        "planning_wall_time": _ms([s.info["wall_seconds"] for s in planned if s.info]),
        "reference_time": _ms([s.info["reference_seconds"] for s in ref]),
        "reference_identical": sum(bool(s.info["identical"]) for s in ref),
        "reference_compared": len(ref),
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
    replan: bool = True
    """Closed loop (replanning after every action) or open loop (the first plan only)."""
    controller: str = "oracle"
    """What executed the abstract actions: ``oracle`` or the learned policy bundle's path."""
    revisit_mask: bool = False
    """Whether a revisited state masked the actions executed from it before (closed loop)."""

    def summary(self) -> dict[str, Any]:
        """:func:`summarise` of the episodes, against the paper's figure for this mode."""
        return summarise(self.episodes, self.setting.paper_for(self.replan, self.controller))

    def to_json(self) -> dict[str, Any]:
        s = self.setting
        return {
            "setting": s.name,
            "mode": MODES[self.replan],
            "env": s.setting,
            "split": s.split,
            "title": s.title,
            "options": s.options(),
            "source": self.source,
            "controller": self.controller,
            "revisit_mask": self.revisit_mask,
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
    replan: bool = True,
    progress: bool = True,
    envs: int = 1,
    executor: Executor | None = None,
    revisit_mask: bool = True,
) -> SettingResult:
    """Run ``num_tasks`` tasks (seeds ``seed + i``) of ``setting``, open loop unless ``replan``.

    With a :class:`BundleSource` that checks the reference planner, ``reference_tasks`` limits
    that check to the first tasks (``None``: all). With ``envs > 1`` that many environments run
    side by side and every replanning step plans all of them in one call (the source must have
    ``propose_batch``); the episodes are the same, and each step's planning time is its share of
    the batched call. ``executor`` executes abstract actions (default: the oracle controller;
    a learned low-level policy: :class:`parl.policies.runtime.PolicyExecutor`). ``revisit_mask``:
    see :mod:`parl.planning.closed_loop`.
    """
    spec = eval_setting(setting) if isinstance(setting, str) else setting
    wants_reference = getattr(source, "reference", False)
    if isinstance(envs, bool) or not isinstance(envs, int) or envs < 1:
        raise InputError(f"envs must be an integer of at least 1, got {envs!r}")
    if envs > 1 and not hasattr(source, "propose_batch"):
        raise InputError(f"{type(source).__name__} cannot plan many episodes at once (envs > 1)")
    if envs > 1 and wants_reference and reference_tasks is not None:
        raise InputError("the reference check of the first tasks runs one episode at a time")
    seeds = task_seeds(num_tasks, seed)
    episodes: list[Episode] = []
    start = time.perf_counter()
    bar = tqdm(seeds, desc=spec.name, unit="task", disable=not progress)
    if envs > 1:
        done = [0, 0]  # episodes finished, successes

        def tick(episode: Episode) -> None:
            done[0] += 1
            done[1] += episode.success
            bar.update()
            bar.set_postfix(success=f"{done[1] / done[0]:.3f}")

        pool = [spec.make_env() for _ in range(min(envs, len(seeds)))]
        episodes = run_episodes(
            pool,
            seeds,
            source,
            replan=replan,
            max_actions=max_actions,
            on_episode=tick,
            executor=executor,
            revisit_mask=revisit_mask,
        )
        bar.close()
    else:
        env = spec.make_env()
        for i, s in enumerate(bar):
            if wants_reference:
                source.reference = reference_tasks is None or i < reference_tasks  # type: ignore[attr-defined]
            episodes.append(
                run_episode(
                    env,
                    s,
                    source,
                    replan=replan,
                    max_actions=max_actions,
                    executor=executor,
                    revisit_mask=revisit_mask,
                )
            )
            bar.set_postfix(success=f"{sum(e.success for e in episodes) / len(episodes):.3f}")
    if wants_reference:
        source.reference = True  # type: ignore[attr-defined]
    return SettingResult(
        spec,
        episodes,
        source_name or type(source).__name__,
        search or {},
        seed,
        time.perf_counter() - start,
        replan,
        "oracle" if executor is None else str(getattr(executor, "name", type(executor).__name__)),
        revisit_mask and replan,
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


def open_planner(bundle_dir: str | Path, threads: int | None = None) -> Planner:
    """The planner of a checked BabyAI bundle; ``threads=None``: the count the bundle stores."""
    import parl

    check_bundle(load_bundle(bundle_dir))
    return parl.load(bundle_dir, **({} if threads is None else {"threads": threads}))


def search_settings(planner: Planner, **given: Any) -> SearchSettings:
    """The planner's settings (those its bundle stores) with each ``given`` one not ``None``."""
    return replace(planner.settings, **{k: v for k, v in given.items() if v is not None})


def planner_threads(planner: Planner) -> int:
    """The planner's inference threads (1 where the planner does not say)."""
    return int(getattr(planner, "threads", 1))


def search_record(planner: Planner, settings: SearchSettings) -> dict[str, Any]:
    """The settings and thread count a run used, as its results file records them."""
    return {**settings.as_dict(), "threads": planner_threads(planner)}


def evaluate_bundle(
    bundle_dir: str | Path,
    settings: list[str],
    *,
    num_tasks: int = DEFAULT_TASKS,
    seed: int = TEST_SEED,
    search: dict[str, Any] | None = None,
    threads: int | None = None,
    reference: bool = False,
    reference_tasks: int | None = None,
    replan: bool = True,
    progress: bool = True,
    envs: int = 1,
    executor: Executor | None = None,
    revisit_mask: bool = True,
) -> list[SettingResult]:
    """Evaluate one BabyAI bundle on each named setting (see :data:`EVAL_SETTINGS`).

    ``search`` overrides single search settings (a ``None`` value keeps the bundle's); ``threads``
    likewise. The results record the settings actually used.
    """
    specs = [eval_setting(s) for s in settings]
    check_disjoint(load_bundle(bundle_dir).manifest, task_seeds(num_tasks, seed))
    planner = open_planner(bundle_dir, threads)
    used = search_settings(planner, **(search or {}))
    source = BundleSource(planner, used, reference=reference, threads=planner_threads(planner))
    return [
        evaluate_setting(
            spec,
            source,
            num_tasks=num_tasks,
            seed=seed,
            source_name=f"bundle {Path(bundle_dir)}",
            search=search_record(planner, used),
            reference_tasks=reference_tasks,
            replan=replan,
            progress=progress,
            envs=envs,
            executor=executor,
            revisit_mask=revisit_mask,
        )
        for spec in specs
    ]
