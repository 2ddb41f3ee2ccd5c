"""One closed-loop episode: plan, execute the first abstract action, replan, until done.

At every replanning step the source plans from the current observation to the goal parsed from
the mission; the oracle controller executes the plan's first action; an action that just failed is
masked at the root of the next search. An action that changed nothing (it failed before moving,
or picked up what was already carried) is masked too, and the masks accumulate while the state
stays the same: the deterministic search would otherwise propose the same action again.
The episode succeeds when the env reports the mission done within its 200 low-level steps. Each
step records the action, whether the environment could execute it, whether it brought the true
goal one symbolic step closer, and the planning time.

Failure kinds (:func:`failure_kind`), by cause:

* ``no plan``: the search found no sequence reaching the goal;
* ``step limit``: every executed action was feasible and progressed, but 200 steps ran out;
* ``infeasible plan``: the planner chose an action the environment could not execute;
* ``wrong plan``: every action was feasible, yet some did not lead towards the goal.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from parl.actions import AbstractAction
from parl.planning.sources import PlanSource, Proposal

MAX_ABSTRACT_ACTIONS = 40
FAILURE_KINDS = ("wrong plan", "infeasible plan", "no plan", "step limit")


@dataclass
class Step:
    """One replanning step and the execution of its first action."""

    plan: list[str]
    scores: list[float]
    accepted: bool
    seconds: float
    action: str = ""
    feasible: bool = False
    reason: str = ""
    low_steps: int = 0
    progress: bool = False
    cut_off: bool = False
    """The step limit ended the episode during this action."""
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class Episode:
    """The outcome of one test task."""

    seed: int
    mission: str
    goal: str
    plan_length: int
    success: bool = False
    steps: int = 0
    end: str = ""
    failure: str | None = None
    trace: list[Step] = field(default_factory=list)

    @property
    def replans(self) -> int:
        """Planning calls after the first."""
        return max(0, len(self.trace) - 1)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["replans"] = self.replans
        return out


def failure_kind(episode: Episode) -> str | None:
    """The cause of a failed episode (one of :data:`FAILURE_KINDS`), ``None`` for a success."""
    if episode.success:
        return None
    if episode.end == "no plan":
        return "no plan"
    executed = [s for s in episode.trace if s.action and not s.cut_off]
    if any(not s.feasible for s in executed):
        return "infeasible plan"
    if episode.end == "step limit" and all(s.progress for s in executed):
        return "step limit"
    return "wrong plan"


def _distance(env: Any, goal: AbstractAction) -> int | None:
    from parl.envs.babyai import shortest_plan

    plan = shortest_plan(env, goal)
    return None if plan is None else len(plan)


def run_episode(
    env: Any,
    seed: int,
    source: PlanSource,
    *,
    max_actions: int = MAX_ABSTRACT_ACTIONS,
    max_feasible: int | None = None,
    on_step: Callable[[Step, Proposal], None] | None = None,
) -> Episode:
    """Reset ``env`` (a PARL BabyAI env, possibly wrapped) with ``seed`` and run the loop.

    ``on_step`` is called after each plan, before its first action is executed (the demo uses it
    to caption frames). With ``max_feasible`` the episode ends (``"action limit"``) once that
    many actions were executed successfully (on-policy data collection caps episodes this way).
    """
    from parl.envs.babyai import execute, goal_action
    from parl.language import goal_from_sentence

    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    mission = info["mission"]
    goal = goal_from_sentence(mission, source.schema)
    truth = goal_action(u)
    episode = Episode(seed, mission, str(goal), int(info["plan_length"]))
    exclude: list[AbstractAction] = []
    distance = _distance(u, truth)
    while True:
        if len(episode.trace) >= max_actions:
            episode.end = "action limit"
            break
        before = u.last_obs.copy()
        proposal = source.propose(env, before.astype("float32"), goal, exclude)
        step = Step(
            [str(a) for a in proposal.actions],
            [float(s) for s in proposal.scores],
            bool(proposal.accepted),
            float(proposal.seconds),
            info=dict(proposal.info),
        )
        episode.trace.append(step)
        if not proposal.found:
            episode.end = "no plan"
            break
        action = proposal.actions[0]
        step.action = str(action)
        if on_step is not None:
            on_step(step, proposal)
        result = execute(env, action)
        step.feasible, step.reason, step.low_steps = result.success, result.reason, result.steps
        step.cut_off = result.truncated
        episode.steps += result.steps
        after = _distance(u, truth)
        step.progress = result.success and (
            after is not None and distance is not None and after < distance
        )
        distance = after
        if result.terminated:
            episode.success = u.carrying is not None and u.carrying in u.instrs.desc.obj_set
            episode.end = "success" if episode.success else "mission failed"
            break
        if np.array_equal(before, u.last_obs):
            exclude.append(action)  # nothing changed: the earlier masks still hold
        else:
            exclude = [] if result.success else [action]
        if result.truncated or episode.steps >= u.max_steps:
            episode.end = "step limit"
            break
        if max_feasible is not None and sum(s.feasible for s in episode.trace) >= max_feasible:
            episode.end = "action limit"
            break
    episode.failure = failure_kind(episode)
    return episode
