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


#: Most inference threads a planner may ask for (ONNX Runtime intra-op threads).
MAX_THREADS = 64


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

    def __post_init__(self) -> None:
        for name in ("beam_width", "horizon", "max_batch", "transition_batch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(
                    f"search setting {name} must be an integer of at least 1, got {value!r}"
                )
        t = self.accept_threshold
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating)) or not 0 <= t <= 1:
            raise InputError(f"search setting accept_threshold must be in [0, 1], got {t!r}")
        for name in ("exhaustive", "dedupe", "prune"):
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


def check_threads(threads: Any) -> int:
    """``threads`` as an int in ``1 .. MAX_THREADS``, else :class:`InputError`."""
    ok = isinstance(threads, (int, np.integer)) and not isinstance(threads, bool)
    if not ok or not 1 <= threads <= MAX_THREADS:
        raise InputError(f"threads must be an integer in 1..{MAX_THREADS}, got {threads!r}")
    return int(threads)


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


def resolve_goal(goal: Goal, schema: ActionSchema) -> AbstractAction:
    """Turn a goal (action, pattern, sentence, word list or token ids) into a validated pattern."""
    if isinstance(goal, AbstractAction):
        pattern = goal
    elif isinstance(goal, str):
        from parl.language import goal_from_sentence

        pattern = goal_from_sentence(goal, schema)
    else:
        items = list(goal)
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
            raise SchemaError(f"cannot read a goal from {goal!r}")
    schema.validate_pattern(pattern)
    return pattern


class Planner:
    """Plans over one bundle with the Rust search. Safe to share between threads.

    ``settings`` and ``threads`` default to those the bundle stores (its manifest's ``search``,
    chosen on validation tasks); a keyword of :meth:`plan` still overrides one setting per call.
    """

    def __init__(
        self,
        path: str | Path,
        threads: int | None = None,
        settings: SearchSettings | None = None,
    ):
        from parl import _core
        from parl._ort import ensure_runtime
        from parl.models.shipped import resolve_bundle

        path = resolve_bundle(path)
        self.bundle: Bundle = load_bundle(path)
        stored, stored_threads = stored_search(self.bundle)
        self.threads = stored_threads if threads is None else check_threads(threads)
        if settings is not None and not isinstance(settings, SearchSettings):
            raise InputError(f"settings must be a SearchSettings, got {type(settings).__name__}")
        self.settings = settings or stored
        ensure_runtime()
        self._core = _core.Planner(str(path), self.threads)
        self.schema = self.bundle.schema

    def __repr__(self) -> str:
        return f"Planner({str(self.bundle.path)!r}, domain={self.bundle.domain!r})"

    def _observations(
        self, observations: np.ndarray, masks: np.ndarray | None, single: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        obs = np.asarray(observations)
        shape = self.bundle.observation_shape
        want = (1, *shape) if single else (obs.shape[0] if obs.ndim else 0, *shape)
        if single and obs.shape == shape:
            obs = obs[None]
        if obs.shape != want:
            raise InputError(
                f"observation has shape {np.asarray(observations).shape}, the bundle expects"
                f" {shape if single else ('n', *shape)}"
            )
        if obs.dtype != np.float32:
            if not np.issubdtype(obs.dtype, np.number) or np.issubdtype(
                obs.dtype, np.complexfloating
            ):
                raise InputError(f"observation has dtype {obs.dtype}, expected float32")
            obs = obs.astype(np.float32)
        if self.bundle.num_objects:
            if masks is None:
                raise InputError(
                    f"this object-centric bundle needs an object mask of {self.bundle.num_objects}"
                    " booleans per observation"
                )
            masks = np.asarray(masks, dtype=bool).reshape(len(obs), -1)
            if masks.shape[1] != self.bundle.num_objects:
                raise InputError(
                    f"object mask has {masks.shape[1]} entries, expected {self.bundle.num_objects}"
                )
        elif masks is not None:
            raise InputError("this bundle takes no object mask")
        return np.ascontiguousarray(obs.reshape(len(obs), -1)), masks

    def _exclude(self, exclude: Sequence[AbstractAction | int]) -> list[int]:
        out = []
        for a in exclude:
            out.append(int(a) if isinstance(a, (int, np.integer)) else self.schema.action_index[a])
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
        """Plan from many observations at once; their model calls share batches."""
        s = settings or self.settings
        if overrides:
            unknown = set(overrides) - set(s.as_dict())
            if unknown:
                raise InputError(f"unknown search settings {sorted(unknown)}")
            s = SearchSettings(**{**s.as_dict(), **overrides})
        if from_latents:
            obs = np.ascontiguousarray(np.asarray(observations, dtype=np.float32))
            obs = obs.reshape(len(obs), -1)
        else:
            obs, masks = self._observations(observations, masks, _single)
        patterns = [resolve_goal(g, self.schema) for g in goals]
        if len(patterns) != len(obs):
            raise InputError(f"{len(obs)} observations but {len(patterns)} goals")
        excl = [self._exclude(e) for e in (excludes or [()] * len(obs))]
        raw = self._core.plan_batch(
            obs,
            masks,
            [(p.verb, [sorted(a) for a in p.args]) for p in patterns],
            excl,
            s.as_dict(),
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
    model: str | Path, threads: int | None = None, settings: SearchSettings | None = None
) -> Planner:
    """Open a bundle as a :class:`Planner`: a shipped model by name (``"babyai/key-door"``, see
    :func:`parl.models.shipped.shipped_models`) or a bundle directory."""
    return Planner(model, threads=threads, settings=settings)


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
