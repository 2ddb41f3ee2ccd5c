"""One episode of a plan source on a BabyAI task, with or without replanning.

**Closed loop** (the default): at every replanning step the source plans from the current
observation to the goal parsed from the mission; the oracle controller executes the plan's first
action; replan. An action that failed, or changed nothing (picked up what was already carried),
is masked at the root of the next search, and the masks accumulate until an action takes effect:
walking about does not make an infeasible action feasible (a learned policy moves before it gives
up), and the deterministic search would otherwise propose the failed actions again in turn.

**Revisit masks** (closed loop, on unless ``revisit_mask=False``): at a state seen before in the
episode (the same observation, whichever way the agent faces), the actions executed from it before
are masked too. Without them a deterministic planner that walked back into a state chooses as it
did there and the episode cycles (``(pick-up key) (pick-up ball) (pick-up key) ...``) until the
action limit; on the first 100 validation tasks, 57 of the shipped Two-Corridors model's 58
failed episodes repeated an action pair at least 3 times.

The revisit masks yield when they leave no plan: the search runs again with the failed actions
masked alone, and the episode goes on (an action done before here, rather than none). With a
first-action floor (a search setting) the masks often leave none: on the first 300 validation
tasks of Two-Corridors at floor 0.05, 294 successes with this rule against 293 without it.

**Open loop** (``replan=False``, the paper's "without replanning" ablation): the first plan is
executed action after action with the oracle controller, no replanning and no masks; the episode
ends when the plan ends (``"plan ended"``), an action fails (``"action failed"``) or the mission
is done. Steps after the first record the rest of that plan and ``planned=False``.

**Unaccepted plans** (score below the accept threshold) are executed anyway: a plan is "no plan"
only when the search found no sequence reaching the goal. The other rule, stopping at an unaccepted
plan as ``no plan``, was compared on the first 40 validation tasks (seeds from ``VALIDATION_SEED``)
at threshold 0.99. Executing anyway against stopping, with replanning: the shipped Key-Door bundle
(beam 8) 39/40 against 18/40 (57 of 312 plans unaccepted); the All-Objects explore-v5 bundle (beam
64, dedupe) 38/40 against 13/40 (68 of 255). Open loop: 2/40 against 1/40, and 37/40 against 15/40.
A below-threshold plan is mostly still right; when it is not, the failed action is masked and the
next plan corrects it.

The episode succeeds when the env reports the mission done within its 200 low-level steps. Each
step records the action, whether the environment could execute it, whether it brought the true
goal one symbolic step closer, and the planning time.

Failure kinds (:func:`failure_kind`), by cause:

* ``policy failed``: a learned low-level policy failed, at least once, to execute an action the
  oracle controller could have executed there (by :mod:`parl.envs.babyai.rules`); checked first,
  since the episode went on from a state the plan had not chosen;
* ``no plan``: the search found no sequence reaching the goal;
* ``step limit``: every executed action was feasible and progressed, but 200 steps ran out;
* ``infeasible plan``: the planner chose an action the environment could not execute;
* ``wrong plan``: every action was feasible, yet some did not lead towards the goal (or, open
  loop, the plan ended before the mission was done).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from parl.actions import AbstractAction, ActionSchema
from parl.planning.sources import BatchPlanSource, PlanSource, Proposal

MAX_ABSTRACT_ACTIONS = 40
FAILURE_KINDS = ("wrong plan", "infeasible plan", "no plan", "step limit", "policy failed")

#: Executes one abstract action in an env: the oracle controller
#: (:func:`parl.envs.babyai.execute`) or a learned policy
#: (:class:`parl.policies.runtime.PolicyExecutor`).
Executor = Callable[[Any, AbstractAction], Any]


@dataclass
class Step:
    """One executed action and the plan it came from (closed loop: one replanning step)."""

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
    execution_seconds: float = 0.0
    """Wall time of executing the action (controller or learned policy, env steps included)."""
    executable: bool | None = None
    """Whether the oracle controller could have executed the action here (the rules say so);
    ``None`` in files written before it was recorded."""
    info: dict[str, Any] = field(default_factory=dict)
    planned: bool = True
    """Whether the search ran for this step (open loop: only for the first)."""


@dataclass
class Episode:
    """The outcome of one task."""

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
        return max(0, sum(s.planned for s in self.trace) - 1)

    def to_json(self) -> dict[str, Any]:
        """The episode as results files store it: scores to 4 decimals, times to 10 us (the
        reports print 3 decimals and tenths of a millisecond; full floats doubled the files)."""
        out = asdict(self)
        out["replans"] = self.replans
        for step in out["trace"]:
            step["scores"] = [round(x, 4) for x in step["scores"]]
            step["seconds"] = round(step["seconds"], 5)
            step["execution_seconds"] = round(step["execution_seconds"], 5)
            step["info"] = {
                k: round(v, 5) if isinstance(v, float) else v for k, v in step["info"].items()
            }
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Episode:
        """The episode of :meth:`to_json` (older files without ``planned`` read as planned)."""
        keys = {f.name for f in fields(Step)}
        trace = [Step(**{k: v for k, v in s.items() if k in keys}) for s in data["trace"]]
        own = {f.name for f in fields(cls)} - {"trace"}
        return cls(**{k: v for k, v in data.items() if k in own}, trace=trace)


def abstract_state(observation: np.ndarray) -> bytes:
    """A key of the observation that ignores which way the agent faces (its cell's values
    blanked; where it stands, the layout, the doors' states and what is carried are kept)."""
    from parl.envs.babyai.observation import AGENT_IDX

    cells = np.asarray(observation).astype(np.uint8)
    cells[cells[..., 0] == AGENT_IDX, :3] = 0
    return cells.tobytes()


def failure_kind(episode: Episode) -> str | None:
    """The cause of a failed episode (one of :data:`FAILURE_KINDS`), ``None`` for a success."""
    if episode.success:
        return None
    executed = [s for s in episode.trace if s.action and not s.cut_off]
    if any(s.executable and not s.feasible for s in executed):
        return "policy failed"
    if episode.end == "no plan":
        return "no plan"
    if any(not s.feasible for s in executed):
        return "infeasible plan"
    if episode.end == "step limit" and all(s.progress for s in executed):
        return "step limit"
    return "wrong plan"


def _distance(env: Any, goal: AbstractAction) -> int | None:
    from parl.envs.babyai import shortest_plan

    plan = shortest_plan(env, goal)
    return None if plan is None else len(plan)


@dataclass(frozen=True)
class Request:
    """What an episode asks its source for: a plan from ``observation`` to ``goal``, with the
    first actions ``exclude`` masked."""

    env: Any
    observation: np.ndarray
    goal: AbstractAction
    exclude: tuple[AbstractAction, ...]


def run_episode(
    env: Any,
    seed: int,
    source: PlanSource,
    *,
    replan: bool = True,
    max_actions: int = MAX_ABSTRACT_ACTIONS,
    max_feasible: int | None = None,
    on_step: Callable[[Step, Proposal], None] | None = None,
    executor: Executor | None = None,
    revisit_mask: bool = True,
) -> Episode:
    """Reset ``env`` (a PARL BabyAI env, possibly wrapped) with ``seed`` and run the episode.

    ``replan=False`` runs it open loop; ``revisit_mask`` (closed loop) masks at a revisited state
    the actions executed from it before (see the module docstring). ``on_step`` is called before
    each action is executed with the plan it heads (the demo uses it to caption frames). With
    ``max_feasible`` the episode ends (``"action limit"``) once that many actions were executed
    successfully (on-policy data collection caps episodes this way). ``executor`` executes each
    abstract action (default: the oracle controller).
    """
    episode = episode_steps(
        env,
        seed,
        source.schema,
        replan=replan,
        max_actions=max_actions,
        max_feasible=max_feasible,
        on_step=on_step,
        executor=executor,
        revisit_mask=revisit_mask,
    )
    try:
        request = next(episode)
        while True:
            r = request
            request = episode.send(source.propose(r.env, r.observation, r.goal, list(r.exclude)))
    except StopIteration as done:
        return done.value


def run_episodes(
    envs: Sequence[Any],
    seeds: Sequence[int],
    source: BatchPlanSource,
    *,
    replan: bool = True,
    max_actions: int = MAX_ABSTRACT_ACTIONS,
    on_episode: Callable[[Episode], None] | None = None,
    executor: Executor | None = None,
    revisit_mask: bool = True,
) -> list[Episode]:
    """The episodes of ``seeds`` (in that order), ``len(envs)`` at a time.

    The envs are split into two halves, each planned in one ``propose_batch`` call on a worker
    thread of two (the Rust search releases the GIL and each graph keeps a session per concurrent
    call, so both halves can be planned at once, and their episodes' model calls share batches);
    a half whose plans are back executes its actions in Python while the other is planned. Each
    episode is the one :func:`run_episode` gives, since a batched search makes the plans it
    makes root by root, whatever the batch.
    """
    if not envs:
        raise ValueError("run_episodes needs at least one env")
    queue = list(enumerate(seeds))[::-1]
    done: dict[int, Episode] = {}
    active: dict[int, tuple[int, Generator[Request, Proposal, Episode], Request]] = {}

    def finish(index: int, episode: Episode) -> None:
        done[index] = episode
        if on_episode is not None:
            on_episode(episode)

    def start(slot: int) -> None:
        while queue:
            index, seed = queue.pop()
            episode = episode_steps(
                envs[slot],
                seed,
                source.schema,
                replan=replan,
                max_actions=max_actions,
                executor=executor,
                revisit_mask=revisit_mask,
            )
            try:
                active[slot] = (index, episode, next(episode))
                return
            except StopIteration as finished:
                finish(index, finished.value)

    def advance(slots: list[int], proposals: list[Proposal]) -> None:
        for slot, proposal in zip(slots, proposals, strict=True):
            index, episode, _ = active[slot]
            try:
                active[slot] = (index, episode, episode.send(proposal))
            except StopIteration as finished:
                del active[slot]
                finish(index, finished.value)
                start(slot)

    def plan(half: int) -> None:
        slots = sorted(k for k in active if k % 2 == half)
        if slots:
            requests = [active[k][2] for k in slots]
            queued.append((half, slots, worker.submit(source.propose_batch, requests)))

    for slot in range(min(len(envs), len(seeds))):
        start(slot)
    queued: deque[tuple[int, list[int], Future[list[Proposal]]]] = deque()
    with ThreadPoolExecutor(max_workers=2) as worker:
        plan(0)
        plan(1)
        while queued:  # a worker plans the other half while this one acts
            half, slots, future = queued.popleft()
            advance(slots, future.result())
            plan(half)
    return [done[i] for i in range(len(seeds))]


def episode_steps(
    env: Any,
    seed: int,
    schema: ActionSchema,
    *,
    replan: bool = True,
    max_actions: int = MAX_ABSTRACT_ACTIONS,
    max_feasible: int | None = None,
    on_step: Callable[[Step, Proposal], None] | None = None,
    executor: Executor | None = None,
    revisit_mask: bool = True,
) -> Generator[Request, Proposal, Episode]:
    """One episode as a coroutine: yields each :class:`Request` for a plan, is sent the
    :class:`Proposal`, and returns the :class:`Episode` (see :func:`run_episode`)."""
    from parl.envs.babyai import execute, goal_action, rules
    from parl.language import goal_from_sentence

    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    mission = info["mission"]
    goal = goal_from_sentence(mission, schema)
    truth = goal_action(u)
    episode = Episode(seed, mission, str(goal), int(info["plan_length"]))
    exclude: list[AbstractAction] = []
    tried: dict[bytes, list[AbstractAction]] = {}  # revisit masks: state -> actions taken there
    distance = _distance(u, truth)
    proposal = Proposal(())
    while True:
        if len(episode.trace) >= max_actions:
            episode.end = "action limit"
            break
        before = u.last_obs.copy()
        planned = replan or not episode.trace
        state = abstract_state(before) if revisit_mask and replan else None
        if planned:
            masked = [*exclude]
            if state is not None:
                masked += [a for a in tried.get(state, []) if a not in exclude]
            observation = before.astype("float32")
            proposal = yield Request(env, observation, goal, tuple(masked))
            if not proposal.found and len(masked) > len(exclude):  # revisit masks yield
                first = proposal
                proposal = yield Request(env, observation, goal, tuple(exclude))
                proposal = replace(
                    proposal,
                    seconds=first.seconds + proposal.seconds,
                    info={**proposal.info, "revisit_masks_lifted": True},
                )
        else:
            rest = proposal.actions[1:]
            proposal = replace(proposal, actions=rest, scores=proposal.scores[1:], seconds=0.0)
            if not rest:
                episode.end = "plan ended"
                break
        step = Step(
            [str(a) for a in proposal.actions],
            [float(s) for s in proposal.scores],
            bool(proposal.accepted),
            float(proposal.seconds),
            info=dict(proposal.info) if planned else {},
            planned=planned,
        )
        episode.trace.append(step)
        if not proposal.found:
            episode.end = "no plan"
            break
        action = proposal.actions[0]
        if state is not None:
            tried.setdefault(state, []).append(action)
        step.action = str(action)
        if on_step is not None:
            on_step(step, proposal)
        step.executable = action in rules.feasible_actions(before)
        t0 = time.perf_counter()
        result = (executor or execute)(env, action)
        step.execution_seconds = time.perf_counter() - t0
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
        if result.success and not np.array_equal(before, u.last_obs):
            exclude = []  # an effect: what failed before may be feasible now
        else:
            exclude.append(action)  # no effect: the earlier masks still hold
        if result.truncated or episode.steps >= u.max_steps:
            episode.end = "step limit"
            break
        if not replan and not result.success:
            episode.end = "action failed"
            break
        if max_feasible is not None and sum(s.feasible for s in episode.trace) >= max_feasible:
            episode.end = "action limit"
            break
    episode.failure = failure_kind(episode)
    return episode
