"""Why a bundle's closed loop goes wrong: the model's view of the true plan at each replanning step.

At every replanning step the symbolic planner's shortest plan from the true state is rolled
through the bundle (encode, then feasibility and transition along the plan, as the search does)
and its min-feasibility compared with the plan the search chose. A step whose executed action did
not bring the goal one step closer is a wrong choice, of one of :data:`CAUSES`:

* ``search miss``: the model rates the true plan better than the chosen one (accepted while the
  chosen one is not or is longer, or a higher score when neither is accepted): a wider or better
  search over the same model would have taken it;
* ``model prefers a wrong plan``: the chosen plan is accepted and the true plan is not, or is no
  shorter: the model believes a way to the goal that is not one;
* ``model underrates the true plan``: neither is accepted and the chosen plan scores at least as
  well: the model misjudges a step of the true plan (the weakest step's index is recorded).

The split tells where effort pays: search misses call for search, the other two for the model.
The depth profile (:func:`depth_profile`) says where along the true plan the model's judgement
fails: the feasibility it gives each true step by the step's depth (0: the root, on the real
state; deeper: on latents rolled by the transition), over every replanning step.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from parl.actions import AbstractAction

CAUSES = ("search miss", "model prefers a wrong plan", "model underrates the true plan")


@dataclass(frozen=True)
class StepView:
    """One replanning step: the chosen plan and the model's scores of the true plan."""

    seed: int
    step: int
    progress: bool
    chosen: list[str]
    chosen_score: float
    chosen_accepted: bool
    true_plan: list[str]
    true_scores: list[float]
    cause: str | None


def classify(
    chosen_score: float,
    chosen_accepted: bool,
    chosen_length: int,
    true_score: float,
    true_length: int,
    threshold: float,
) -> str:
    """The cause (one of :data:`CAUSES`) of a wrong choice, from the two plans' scores."""
    true_accepted = true_score >= threshold
    if true_accepted:
        if not chosen_accepted or chosen_length > true_length:
            return CAUSES[0]
        return CAUSES[1]
    if chosen_accepted:
        return CAUSES[1]
    return CAUSES[0] if true_score > chosen_score else CAUSES[2]


def sequence_scores(
    model: Any, schema: Any, observation: np.ndarray, plan: Sequence
) -> list[float]:
    """Feasibility of each action of ``plan`` along the model's rollout from ``observation``."""
    table = np.asarray(schema.token_table, np.int64)
    latent = model.encode(np.asarray(observation, np.float32)[None])
    scores = []
    for action in plan:
        tokens = table[[schema.action_index[action]]]
        scores.append(float(model.feasibility(latent, tokens, None)[0]))
        latent = model.transition(latent, tokens, None)
    return scores


def depth_profile(views: Sequence[StepView], threshold: float) -> list[dict[str, Any]]:
    """Per depth along the true plans of ``views``: how many true steps lie there, their mean
    feasibility and the share scored below ``threshold``, overall and per verb (``verbs``: a
    weak depth is often one kind of action, such as the pick-up right after a rolled open)."""
    by_depth: dict[int, list[float]] = {}
    by_verb: dict[int, dict[str, list[float]]] = {}
    for view in views:
        for depth, (action, score) in enumerate(zip(view.true_plan, view.true_scores, strict=True)):
            by_depth.setdefault(depth, []).append(score)
            by_verb.setdefault(depth, {}).setdefault(verb_of(action), []).append(score)

    def stats(scores: list[float]) -> dict[str, Any]:
        return {
            "steps": len(scores),
            "mean": round(float(np.mean(scores)), 3),
            "below_threshold": round(float(np.mean(np.asarray(scores) < threshold)), 3),
        }

    return [
        {
            "depth": depth,
            **stats(scores),
            "verbs": {v: stats(by_verb[depth][v]) for v in sorted(by_verb[depth])},
        }
        for depth, scores in sorted(by_depth.items())
    ]


def verb_of(action: str) -> str:
    """The verb of a formatted action, ``"(pick-up red key)"`` -> ``"pick-up"``."""
    words = action.strip("()").split()
    return words[0] if words else ""


def diagnose(
    bundle_dir: str | Path,
    setting: str,
    *,
    num_tasks: int = 40,
    seed: int | None = None,
    beam_width: int | None = None,
    horizon: int | None = None,
    accept_threshold: float | None = None,
    dedupe: bool | None = None,
    threads: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the closed loop on validation tasks and classify every wrong choice.

    A search setting or ``threads`` left ``None`` is the bundle's stored one.
    """
    from tqdm import tqdm

    from parl.bundle import load_bundle
    from parl.envs.babyai import goal_action, shortest_plan
    from parl.eval.harness import open_planner, search_record, search_settings
    from parl.eval.intervals import wilson
    from parl.eval.tasks import VALIDATION_SEED, check_disjoint, eval_setting, task_seeds
    from parl.planning.closed_loop import run_episode
    from parl.planning.onnx_model import OnnxModel
    from parl.planning.sources import BundleSource

    eval_setting(setting)
    seeds = task_seeds(num_tasks, VALIDATION_SEED if seed is None else seed)
    check_disjoint(load_bundle(bundle_dir).manifest, seeds)
    planner = open_planner(bundle_dir, threads)
    settings = search_settings(
        planner,
        beam_width=beam_width,
        horizon=horizon,
        accept_threshold=accept_threshold,
        dedupe=dedupe,
    )
    source = BundleSource(planner, settings)
    model = OnnxModel(planner.bundle, threads=1)
    schema = source.schema
    env = eval_setting(setting).make_env()
    views: list[StepView] = []
    successes = 0
    for task_seed in tqdm(seeds, desc=f"diagnose {setting}", disable=not progress):
        truths: list[tuple[list[AbstractAction], list[float]]] = []

        def on_step(step, proposal, truths=truths) -> None:
            u = env.unwrapped
            true = shortest_plan(u, goal_action(u)) or []
            truths.append((true, sequence_scores(model, schema, u.last_obs, true)))

        episode = run_episode(env, task_seed, source, on_step=on_step)
        successes += episode.success
        executed = [s for s in episode.trace if s.action]
        for i, (step, (true, scores)) in enumerate(zip(executed, truths, strict=True)):
            cause = None
            if not step.progress:
                cause = classify(
                    min(step.scores),
                    step.accepted,
                    len(step.plan),
                    min(scores) if scores else 0.0,
                    len(true),
                    settings.accept_threshold,
                )
            views.append(
                StepView(
                    task_seed,
                    i,
                    step.progress,
                    step.plan,
                    float(min(step.scores)),
                    step.accepted,
                    [str(a) for a in true],
                    scores,
                    cause,
                )
            )
    causes = Counter(v.cause for v in views if v.cause)
    weakest = Counter(
        int(np.argmin(v.true_scores)) for v in views if v.cause == CAUSES[2] and v.true_scores
    )
    return {
        "bundle": str(bundle_dir),
        "setting": setting,
        "search": search_record(planner, settings),
        "tasks": len(seeds),
        "success_rate": round(successes / len(seeds), 3),
        "success_ci": [round(b, 3) for b in wilson(successes, len(seeds))],
        "steps": len(views),
        "wrong_choices": sum(causes.values()),
        "causes": {c: causes.get(c, 0) for c in CAUSES},
        "underrated_weakest_step": dict(sorted(weakest.items())),
        "true_plan_by_depth": depth_profile(views, settings.accept_threshold),
        "rows": [asdict(v) for v in views],
    }


def diagnosis_markdown(result: dict[str, Any]) -> str:
    """A short table of the causes, then the true plans' feasibility by depth."""
    from parl.eval.intervals import interval_text, rate_text

    n = max(result["wrong_choices"], 1)
    lines = [
        f"{result['setting']}: success {rate_text(result['success_rate'])}"
        f" (95% CI {interval_text(result['success_ci'])}) over {result['tasks']} tasks,"
        f" {result['wrong_choices']} wrong choices in {result['steps']} replanning steps"
        f" (beam {result['search']['beam_width']}, threshold"
        f" {result['search']['accept_threshold']}, dedupe {result['search']['dedupe']})",
        "",
        "| Cause | Steps | Share |",
        "|---|---|---|",
    ]
    for cause, count in result["causes"].items():
        lines.append(f"| {cause} | {count} | {rate_text(count / n)} |")
    lines += [
        "",
        "| True plan step at depth | Steps | Mean feasibility | Below threshold |",
        "|---|---|---|---|",
    ]
    for row in result.get("true_plan_by_depth", []):
        lines.append(
            f"| {row['depth']} | {row['steps']} | {rate_text(row['mean'])}"
            f" | {rate_text(row['below_threshold'])} |"
        )
    lines += [
        "",
        "| Depth | Verb | Steps | Mean feasibility | Below threshold |",
        "|---|---|---|---|---|",
    ]
    for row in result.get("true_plan_by_depth", []):
        for verb, part in row.get("verbs", {}).items():
            lines.append(
                f"| {row['depth']} | {verb} | {part['steps']} | {rate_text(part['mean'])}"
                f" | {rate_text(part['below_threshold'])} |"
            )
    return "\n".join(lines)
