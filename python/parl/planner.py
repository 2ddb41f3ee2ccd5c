"""The public planner: a bundle, the Rust search, and goals as actions, patterns or sentences."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from parl.actions import AbstractAction, ActionSchema
from parl.bundle import Bundle, load_bundle
from parl.errors import BundleError, InputError, SchemaError

Goal = AbstractAction | str | Sequence[str] | Sequence[int]


#: Most inference threads a planner may ask for (ONNX Runtime intra-op threads), whatever the
#: machine; :func:`machine_threads` is the bound here.
MAX_THREADS = 64


def machine_threads() -> int:
    """Most inference threads a planner may use here: the CPUs this process may use (affinity and
    quotas included), at most :data:`MAX_THREADS`, as the Rust core bounds them (one count)."""
    from parl import _core

    return int(_core.max_threads())


@dataclass(frozen=True)
class SearchSettings:
    """Beam-search settings; a bundle stores the ones chosen on validation tasks (``search``)."""

    beam_width: int = 16
    """Unfinished children kept per depth."""
    horizon: int = 8
    """Maximum plan length in abstract actions."""
    max_batch: int = 256
    """Most (state, action) pairs per feasibility call."""
    transition_batch: int = 256
    """Most states per transition call (small batches suit a snapped transition)."""
    accept_threshold: float = 0.5
    """Plans scoring at least this are accepted, shortest first."""
    exhaustive: bool = False
    """Expand to the horizon even when deeper search cannot change the result."""
    dedupe: bool = False
    """Drop beam nodes whose feasibility signature was already reached at least as well."""
    prune: bool = True
    """Drop children that cannot beat the best finished plan (exact; off only to measure it)."""
    distinct_actions: bool = False
    """Never extend a plan by an action already in it (no plan names an action twice)."""
    first_action_floor: float = 0.0
    """No plan starts with an action scoring below this at the observed state (0: off)."""

    def __post_init__(self) -> None:
        for name in ("beam_width", "horizon", "max_batch", "transition_batch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(
                    f"search setting {name} must be an integer of at least 1, got {value!r}"
                )
        for name in ("accept_threshold", "first_action_floor"):
            t = getattr(self, name)
            if (
                isinstance(t, bool)
                or not isinstance(t, (int, float, np.floating))
                or not 0 <= t <= 1
            ):
                raise InputError(f"search setting {name} must be in [0, 1], got {t!r}")
        for name in ("exhaustive", "dedupe", "prune", "distinct_actions"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InputError(
                    f"search setting {name} must be true or false, got {getattr(self, name)!r}"
                )

    @classmethod
    def from_dict(cls, data: Any, where: str = "search settings") -> SearchSettings:
        """Settings from a mapping of some of the fields (the rest keep their defaults)."""
        if not isinstance(data, dict):
            raise InputError(f"{where} must be a mapping of setting names to values")
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise InputError(f"unknown {where}: {', '.join(map(str, unknown))}")
        return cls(**data)

    def as_dict(self) -> dict[str, Any]:
        return {
            "beam_width": int(self.beam_width),
            "horizon": int(self.horizon),
            "max_batch": int(self.max_batch),
            "transition_batch": int(self.transition_batch),
            "accept_threshold": float(self.accept_threshold),
            "exhaustive": bool(self.exhaustive),
            "dedupe": bool(self.dedupe),
            "prune": bool(self.prune),
            "distinct_actions": bool(self.distinct_actions),
            "first_action_floor": float(self.first_action_floor),
        }


def read_search(search: dict[str, Any]) -> tuple[SearchSettings, int]:
    """A manifest's ``search`` entry (settings fields and ``threads``), validated."""
    raw = dict(search)
    threads = check_threads(raw.pop("threads", 1))
    return SearchSettings.from_dict(raw, "search settings"), threads


def stored_search(bundle: Bundle) -> tuple[SearchSettings, int]:
    """The search settings and inference threads a bundle stores (defaults where it has none)."""
    try:
        return read_search(bundle.manifest.get("search") or {})
    except InputError as exc:
        raise BundleError(f"{bundle.path / 'manifest.json'}, field 'search': {exc}") from None


def check_threads(threads: Any, limit: int = MAX_THREADS) -> int:
    """``threads`` as an int in ``1 .. limit``, else :class:`InputError`."""
    ok = isinstance(threads, (int, np.integer)) and not isinstance(threads, bool)
    if not ok or not 1 <= threads <= limit:
        where = "" if limit == MAX_THREADS else f" (the CPUs available here, at most {MAX_THREADS})"
        raise InputError(f"threads must be an integer in 1..{limit}{where}, got {threads!r}")
    return int(threads)


def check_budget(budget: Any) -> int:
    """``memory_budget_mb`` as a positive int (MiB), else :class:`InputError`."""
    ok = isinstance(budget, (int, np.integer)) and not isinstance(budget, bool)
    if not ok or budget < 1:
        raise InputError(f"memory_budget_mb must be an integer of at least 1 (MiB), got {budget!r}")
    return int(budget)


@dataclass(frozen=True)
class Plan:
    """A plan of abstract actions with each step's feasibility and the search's statistics."""

    actions: tuple[AbstractAction, ...]
    scores: tuple[float, ...]
    score: float
    goal: AbstractAction
    accepted: bool
    stats: dict[str, Any] = field(compare=False)
    indices: tuple[int, ...] = field(default=(), compare=False)

    @property
    def found(self) -> bool:
        """Whether any sequence reaching the goal was found."""
        return bool(self.actions)

    def __len__(self) -> int:
        return len(self.actions)

    def __str__(self) -> str:
        if not self.actions:
            return f"no plan for {self.goal} (searched to depth {self.stats.get('depth')})"
        status = "accepted" if self.accepted else "below threshold"
        lines = [f"plan for {self.goal}: score {self.score:.3f} ({status})"]
        for i, (a, s) in enumerate(zip(self.actions, self.scores, strict=True), 1):
            lines.append(f"  {i}. {a}  feasibility {s:.3f}")
        st = self.stats
        lines.append(
            f"  [{st['evaluations']} evaluations, {st['transitions']} transitions,"
            f" {1000 * st['total_seconds']:.1f} ms]"
        )
        return "\n".join(lines)


_GOAL_KINDS = (
    "an AbstractAction, a sentence (str), a list of words (str) or a list of token ids (int)"
)


def resolve_goal(goal: Goal, schema: ActionSchema) -> AbstractAction:
    """Turn a goal (action, pattern, sentence, word list or token ids) into a validated pattern.

    A sentence may have at most :data:`parl.language.goal.MAX_GOAL_CHARS` characters."""
    if isinstance(goal, AbstractAction):
        pattern = goal
    elif isinstance(goal, str):
        from parl.language import goal_from_sentence

        pattern = goal_from_sentence(goal, schema)
    elif isinstance(goal, (bytes, bytearray, dict)) or not isinstance(goal, Sequence | np.ndarray):
        raise SchemaError(f"a goal is {_GOAL_KINDS}; got {type(goal).__name__} {goal!r:.80}")
    else:
        items = list(goal)
        if len(items) > schema.max_tokens:
            raise SchemaError(
                f"a goal has at most {schema.max_tokens} words or token ids, got {len(items)}"
            )
        if not items:
            raise SchemaError("the goal is empty")
        if all(isinstance(t, (int, np.integer)) for t in items):
            ids = [int(t) for t in items]
            if any(not 0 <= i < len(schema.vocabulary) for i in ids):
                raise SchemaError(f"goal token ids {ids} are outside the vocabulary")
            pattern = schema.decode(ids + [0] * (schema.max_tokens - len(ids)))
        elif all(isinstance(t, str) for t in items):
            verb = schema.verb(items[0])
            if len(verb.slots) != 1 and len(items) > 1:
                raise SchemaError(
                    f"a flat word list cannot say which argument each word of {items} fills;"
                    " pass an AbstractAction"
                )
            pattern = AbstractAction.of(items[0], *([items[1:]] if verb.slots else []))
        else:
            raise SchemaError(f"cannot read a goal from {goal!r:.80}; a goal is {_GOAL_KINDS}")
    schema.validate_pattern(pattern)
    return pattern


class Planner:
    """Plans over one bundle with the Rust search. Safe to share between threads.

    ``settings`` and ``threads`` default to those the bundle stores (its manifest's ``search``,
    chosen on validation tasks); a keyword of :meth:`plan` still overrides one setting per call.
    ``threads`` is at most :func:`machine_threads`. A search whose estimated working set (beam x
    actions x latent size, see the Rust core's ``estimate_memory``) exceeds ``memory_budget_mb``
    (default 4096 MiB) is refused with an :class:`InputError` giving the figure.
    """

    def __init__(
        self,
        path: str | Path,
        threads: int | None = None,
        settings: SearchSettings | None = None,
        memory_budget_mb: int | None = None,
    ):
        from parl import _core
        from parl._ort import ensure_runtime
        from parl.models.shipped import resolve_bundle

        path = resolve_bundle(path)
        self.bundle: Bundle = load_bundle(path)
        stored, stored_threads = stored_search(self.bundle)
        limit = machine_threads()
        # A stored thread count was chosen on another machine: at most what this one has.
        self.threads = (
            min(stored_threads, limit) if threads is None else check_threads(threads, limit)
        )
        if settings is not None and not isinstance(settings, SearchSettings):
            raise InputError(f"settings must be a SearchSettings, got {type(settings).__name__}")
        self.settings = settings or stored
        self.memory_budget_mb = check_budget(
            _core.DEFAULT_MEMORY_BUDGET_MB if memory_budget_mb is None else memory_budget_mb
        )
        ensure_runtime()
        self._core = _core.Planner(str(path), self.threads)
        self.schema = self.bundle.schema

    def __repr__(self) -> str:
        return f"Planner({str(self.bundle.path)!r}, domain={self.bundle.domain!r})"

    def _observations(
        self,
        observations: np.ndarray,
        masks: np.ndarray | None,
        single: bool,
        what: str = "observation",
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Observations (or latents, ``what="latent"``) as ``[n, values]`` float32, at least one,
        with their object masks as ``[n, N]`` booleans; values are checked by the Rust core."""
        try:
            obs = np.asarray(observations)
        except (ValueError, TypeError) as exc:  # ragged nesting, objects numpy cannot hold
            raise InputError(f"cannot read the {what}s as an array: {exc}") from None
        shape = self.bundle.latent_shape if what == "latent" else self.bundle.observation_shape
        want = (1, *shape) if single else (obs.shape[0] if obs.ndim else 0, *shape)
        if single and obs.shape == shape:
            obs = obs[None]
        if what == "latent" and obs.ndim == 2 and obs.shape[1:] == (int(np.prod(shape)),):
            obs = obs.reshape(len(obs), *shape)  # flat latents
        if obs.shape != want:
            raise InputError(
                f"{what} has shape {np.asarray(observations).shape}, the bundle expects"
                f" {shape if single else ('n', *shape)}"
            )
        if len(obs) == 0:
            raise InputError(f"no {what}s to plan from: give at least one")
        if obs.dtype != np.float32:
            if not np.issubdtype(obs.dtype, np.number) or np.issubdtype(
                obs.dtype, np.complexfloating
            ):
                raise InputError(f"{what} has dtype {obs.dtype}, expected float32")
            obs = obs.astype(np.float32)
        if self.bundle.num_objects:
            if masks is None:
                raise InputError(
                    f"this object-centric bundle needs an object mask of {self.bundle.num_objects}"
                    f" booleans per {what}"
                )
            m = np.asarray(masks)
            if m.dtype != bool and not (
                np.issubdtype(m.dtype, np.number) and np.isin(m, (0, 1)).all()
            ):
                raise InputError(f"an object mask holds booleans, got dtype {m.dtype}")
            if m.size % len(obs) or m.ndim > 2:
                raise InputError(
                    f"object masks of shape {m.shape} do not give one mask per {what}"
                    f" ({len(obs)} of {self.bundle.num_objects})"
                )
            masks = m.astype(bool).reshape(len(obs), -1)
            if masks.shape[1] != self.bundle.num_objects:
                raise InputError(
                    f"object mask has {masks.shape[1]} entries, expected {self.bundle.num_objects}"
                )
            empty = np.flatnonzero(~masks.any(axis=1))
            if len(empty):
                raise InputError(
                    f"the object mask of {what} {int(empty[0])} hides every object: at least one"
                    " slot must be present"
                )
        elif masks is not None:
            raise InputError("this bundle takes no object mask")
        return np.ascontiguousarray(obs.reshape(len(obs), -1)), masks

    def _exclude(self, exclude: Sequence[AbstractAction | int] | None) -> list[int]:
        """Excluded first actions as indices: each an action of the schema or its index."""
        if exclude is None:
            return []
        if isinstance(exclude, (str, AbstractAction)) or not isinstance(
            exclude, Sequence | np.ndarray | set | frozenset
        ):
            raise SchemaError(
                "exclude is a list of actions (AbstractAction) or action indices (int),"
                f" got {type(exclude).__name__}"
            )
        n, out = len(self.schema.actions), []
        for a in exclude:
            if isinstance(a, (int, np.integer)) and not isinstance(a, bool):
                if not 0 <= a < n:
                    raise SchemaError(f"excluded action index {a} is outside 0..{n - 1}")
                out.append(int(a))
            elif isinstance(a, AbstractAction) and a in self.schema.action_index:
                out.append(self.schema.action_index[a])
            else:
                raise SchemaError(
                    f"excluded entry {a!r:.80} is not an action of the schema (an AbstractAction"
                    f" it enumerates, or an index in 0..{n - 1})"
                )
        return out

    def plan(
        self,
        observation: np.ndarray,
        goal: Goal,
        *,
        mask: np.ndarray | None = None,
        exclude: Sequence[AbstractAction | int] = (),
        settings: SearchSettings | None = None,
        **overrides: Any,
    ) -> Plan:
        """Plan from one observation to ``goal``; ``exclude`` masks first actions (e.g. one that
        just failed); keyword ``overrides`` change single search settings."""
        return self.plan_batch(
            observation,
            [goal],
            masks=mask,
            excludes=[exclude],
            settings=settings,
            _single=True,
            **overrides,
        )[0]

    def plan_batch(
        self,
        observations: np.ndarray,
        goals: Sequence[Goal],
        *,
        masks: np.ndarray | None = None,
        excludes: Sequence[Sequence[AbstractAction | int]] | None = None,
        settings: SearchSettings | None = None,
        from_latents: bool = False,
        _single: bool = False,
        **overrides: Any,
    ) -> list[Plan]:
        """Plan from many observations at once; their model calls share batches. With
        ``from_latents`` the first argument holds latents (``[n, *latent_shape]`` or flat) instead
        of observations, checked against the bundle's latent range."""
        if settings is not None and not isinstance(settings, SearchSettings):
            raise InputError(f"settings must be a SearchSettings, got {type(settings).__name__}")
        s = settings or self.settings
        if overrides:
            unknown = set(overrides) - set(s.as_dict())
            if unknown:
                raise InputError(f"unknown search settings {sorted(unknown)}")
            s = SearchSettings(**{**s.as_dict(), **overrides})
        what = "latent" if from_latents else "observation"
        obs, masks = self._observations(observations, masks, _single, what)
        if isinstance(goals, (str, AbstractAction)) or not isinstance(goals, Sequence):
            raise InputError(f"goals must be a list of goals, one per {what}; got {goals!r:.80}")
        patterns = [resolve_goal(g, self.schema) for g in goals]
        if len(patterns) != len(obs):
            raise InputError(f"{len(obs)} {what}s but {len(patterns)} goals")
        if excludes is not None and (
            isinstance(excludes, (str, AbstractAction)) or not isinstance(excludes, Sequence)
        ):
            raise InputError(f"excludes must be a list of exclude lists, one per {what}")
        excl = [self._exclude(e) for e in (excludes or [()] * len(obs))]
        if len(excl) != len(obs):
            raise InputError(f"{len(obs)} {what}s but {len(excl)} exclude lists")
        raw = self._core.plan_batch(
            obs,
            masks,
            [(p.verb, [sorted(a) for a in p.args]) for p in patterns],
            excl,
            {**s.as_dict(), "memory_budget_mb": self.memory_budget_mb},
            from_latents,
        )
        actions = self.schema.actions
        return [
            Plan(
                actions=tuple(actions[i] for i in r["actions"]),
                scores=tuple(r["scores"]),
                score=r["score"],
                goal=p,
                accepted=bool(r["actions"]) and r["score"] >= s.accept_threshold,
                stats=r["stats"],
                indices=tuple(r["actions"]),
            )
            for r, p in zip(raw, patterns, strict=True)
        ]

    def encode(self, observations: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray:
        """Latents of a batch of observations, ``[n, *latent_shape]``."""
        obs, masks = self._observations(observations, masks, False)
        return self._core.encode(obs, masks).reshape(len(obs), *self.bundle.latent_shape)


def load(
    model: str | Path,
    threads: int | None = None,
    settings: SearchSettings | None = None,
    memory_budget_mb: int | None = None,
) -> Planner:
    """Open a bundle as a :class:`Planner`: a shipped model by name (``"babyai/key-door"``, see
    :func:`parl.models.shipped.shipped_models`) or a bundle directory."""
    return Planner(model, threads=threads, settings=settings, memory_budget_mb=memory_budget_mb)


_cache: dict[str, Planner] = {}


def plan(
    observation: np.ndarray, goal: Goal, model: str | Path | None = None, **kwargs: Any
) -> Plan:
    """One-off planning: ``parl.plan(obs, "pick up the red key", model="babyai/key-door")``. The
    planner for ``model`` (default: the shipped Key-Door model) is opened once and reused."""
    from parl.models.shipped import DEFAULT_MODEL, resolve_bundle

    key = str(resolve_bundle(DEFAULT_MODEL if model is None else model).resolve())
    if key not in _cache:
        _cache[key] = load(key)
    return _cache[key].plan(observation, goal, **kwargs)
