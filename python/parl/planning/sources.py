"""Plan sources for the closed loop: the Rust planner over a bundle, and the symbolic oracle.

A source proposes a plan from the current state; the closed loop executes its first action. The
bundle source can also run the numpy reference planner on the same state, time it, and record
whether the two plans are identical (the spec the Rust core must match).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from parl.actions import AbstractAction, ActionSchema
from parl.planner import Planner, SearchSettings


@dataclass(frozen=True)
class Proposal:
    """A proposed plan; ``seconds`` is the planning time of this replanning step."""

    actions: tuple[AbstractAction, ...]
    scores: tuple[float, ...] = ()
    score: float = 0.0
    accepted: bool = False
    seconds: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def found(self) -> bool:
        return bool(self.actions)


class PlanSource(Protocol):
    """Anything that proposes plans: ``propose(env, observation, goal, exclude)``."""

    schema: ActionSchema

    def propose(
        self,
        env: Any,
        observation: np.ndarray,
        goal: AbstractAction,
        exclude: Sequence[AbstractAction],
    ) -> Proposal: ...


class BatchPlanSource(Protocol):
    """A source that also plans many states in one call (the vectorised closed loop):
    ``propose_batch(requests)`` returns one proposal per request, each the one ``propose``
    would give."""

    schema: ActionSchema

    def propose_batch(self, requests: Sequence[Any]) -> list[Proposal]: ...


class BundleSource:
    """The Rust planner over a bundle; with ``reference``, also the numpy reference planner."""

    def __init__(
        self,
        planner: Planner,
        settings: SearchSettings | None = None,
        reference: bool = False,
        threads: int = 1,
    ) -> None:
        self.planner = planner
        self.schema = planner.schema
        self.settings = settings or planner.settings
        self.reference = reference
        """Whether to run the reference planner too (may be switched per task)."""
        self._model = None
        if reference:
            from parl.planning.onnx_model import OnnxModel

            self._model = OnnxModel(planner.bundle, threads=threads)
            self._table = np.asarray(self.schema.token_table, dtype=np.int64)

    def propose(
        self,
        env: Any,
        observation: np.ndarray,
        goal: AbstractAction,
        exclude: Sequence[AbstractAction],
    ) -> Proposal:
        start = time.perf_counter()
        plan = self.planner.plan(observation, goal, exclude=list(exclude), settings=self.settings)
        wall = time.perf_counter() - start
        return self._proposal(observation, goal, exclude, plan, wall, plan.stats["total_seconds"])

    def propose_batch(self, requests: Sequence[Any]) -> list[Proposal]:
        """Plans of many :class:`parl.planning.closed_loop.Request` in one ``plan_batch``
        call; each proposal's ``seconds`` is the call's planning time shared out equally."""
        if not requests:
            return []
        start = time.perf_counter()
        plans = self.planner.plan_batch(
            np.stack([r.observation for r in requests]),
            [r.goal for r in requests],
            excludes=[list(r.exclude) for r in requests],
            settings=self.settings,
        )
        n = len(requests)
        wall = (time.perf_counter() - start) / n
        return [
            self._proposal(
                r.observation, r.goal, r.exclude, plan, wall, plan.stats["total_seconds"] / n, n
            )
            for r, plan in zip(requests, plans, strict=True)
        ]

    def _proposal(
        self,
        observation: np.ndarray,
        goal: AbstractAction,
        exclude: Sequence[AbstractAction],
        plan: Any,
        wall: float,
        seconds: float,
        batched: int | None = None,
    ) -> Proposal:
        """The proposal of ``plan`` with its timing (and, if asked, the reference check)."""
        info: dict[str, Any] = {
            "wall_seconds": wall,
            "model_seconds": plan.stats["model_seconds"],
            "evaluations": plan.stats["evaluations"],
        }
        if batched is not None:
            info["batched"] = batched
        if self.reference and self._model is not None:
            info.update(self._reference(observation, goal, exclude, list(plan.indices)))
        return Proposal(plan.actions, plan.scores, plan.score, plan.accepted, seconds, info)

    def _reference(
        self,
        observation: np.ndarray,
        goal: AbstractAction,
        exclude: Sequence[AbstractAction],
        rust: list[int],
    ) -> dict[str, Any]:
        from parl.planning.reference import reference_plan

        assert self._model is not None
        goal_mask = self.schema.goal_mask(goal)
        index = self.schema.action_index
        start = time.perf_counter()
        latent = self._model.encode(np.asarray(observation, np.float32)[None])[0]
        ref = reference_plan(
            self._model.feasibility,
            self._model.transition,
            self._table,
            latent,
            goal_mask,
            exclude=tuple(index[a] for a in exclude),
            feasibility_all=self._model.feasibility_all
            if self.planner.bundle.has_all_actions
            else None,
            **self.settings.as_dict(),
        )
        return {
            "reference_seconds": time.perf_counter() - start,
            "identical": ref.actions == rust,
        }


class OracleSource:
    """The symbolic planner on the true state (:func:`parl.envs.babyai.shortest_plan`).

    Validates the harness: with this source every task must succeed. A plan whose first action is
    masked counts as no plan (the oracle cannot search around a mask).
    """

    def __init__(self) -> None:
        from parl.envs.babyai import SCHEMA

        self.schema = SCHEMA

    def propose(
        self,
        env: Any,
        observation: np.ndarray,
        goal: AbstractAction,
        exclude: Sequence[AbstractAction],
    ) -> Proposal:
        from parl.envs.babyai import shortest_plan

        start = time.perf_counter()
        plan = shortest_plan(env, goal) or []
        seconds = time.perf_counter() - start
        if plan and plan[0] in exclude:
            plan = []
        return Proposal(tuple(plan), (1.0,) * len(plan), float(bool(plan)), bool(plan), seconds)
