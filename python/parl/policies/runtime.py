"""A policy bundle in onnxruntime, and the learned low-level policy as an abstract-action executor.

:func:`load_policy` reads ``policy.json`` and ``policy.onnx`` (no torch needed) and checks what
the bundle declares. :class:`PolicyExecutor` executes one abstract action with a low-level policy
bundle: it feeds the env's observation and the action's tokens to the policy and steps the
primitive action it picks (the most likely one) until the policy says ``done``, the episode ends,
or it has taken ``max_steps`` (it gives up). Whether the abstract action was achieved is read from
the environment, as for the oracle controller (:func:`parl.envs.babyai.achieved`); the policy never
sees it. The result is an :class:`parl.envs.babyai.Execution`, so the closed loop treats a
failed execution like a failed action: it is masked at the next search.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from parl.actions import AbstractAction
from parl.errors import BundleError, InputError

#: Most primitive actions one abstract action may take under a learned policy (the oracle
#: controller's longest segment in the training data is under 60).
MAX_POLICY_STEPS = 64

#: How many times a policy may say ``done`` before an action's effect until it gives up.
STOP_PATIENCE = 3


@dataclass(frozen=True)
class OnnxPolicy:
    """A loaded policy bundle: ``logits(observations, tokens)`` and what it declares."""

    path: Path
    manifest: dict[str, Any]
    session: Any

    @property
    def kind(self) -> str:
        return str(self.manifest["kind"])

    @property
    def vocabulary(self) -> list[str]:
        return list(self.manifest["vocabulary"])

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return tuple(int(v) for v in self.manifest["observation_shape"])

    @property
    def max_tokens(self) -> int:
        return int(self.manifest["max_tokens"])

    def logits(self, observations: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        """``float32 [B, num_actions]`` for observations ``[B, *observation_shape]`` and tokens
        ``[B, max_tokens]``; a wrong shape is an :class:`InputError`."""
        obs = np.asarray(observations, np.float32)
        tok = np.asarray(tokens, np.int64)
        if obs.shape[1:] != self.observation_shape or obs.ndim != len(self.observation_shape) + 1:
            raise InputError(
                f"policy {self.path} takes observations [batch, {list(self.observation_shape)}],"
                f" got {list(obs.shape)}"
            )
        if tok.shape != (len(obs), self.max_tokens):
            raise InputError(
                f"policy {self.path} takes tokens [{len(obs)}, {self.max_tokens}],"
                f" got {list(tok.shape)}"
            )
        if not np.isfinite(obs).all():
            raise InputError(f"policy {self.path}: the observation holds NaN or infinity")
        return self.session.run(["logits"], {"observation": obs, "tokens": tok})[0]


def load_policy(path: str | Path) -> OnnxPolicy:
    """The policy bundle at ``path`` (a directory with ``policy.json``)."""

    from parl.policies.export import FORMAT, MANIFEST

    path = Path(path)
    try:
        manifest = json.loads((path / MANIFEST).read_text())
    except FileNotFoundError as exc:
        raise BundleError(f"{path} has no {MANIFEST}: not a parl policy bundle") from exc
    except json.JSONDecodeError as exc:
        raise BundleError(f"{path / MANIFEST} is not valid JSON: {exc}") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise BundleError(f"{path} is not a parl policy bundle: expected {FORMAT!r}, got {found!r}")
    graph = path / str(manifest.get("graph", ""))
    if graph.parent.resolve() != path.resolve() or not graph.is_file():
        raise BundleError(f"{path}: the policy graph must be a file inside the bundle")
    session = single_thread_session(graph)
    return OnnxPolicy(path, manifest, session)


def single_thread_session(graph: Path) -> Any:
    """An onnxruntime CPU session of ``graph`` on one thread (a low-level step is one small
    call); a graph it cannot load is a :class:`BundleError`."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(str(graph), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # noqa: BLE001 - onnxruntime raises several unrelated classes
        raise BundleError(f"{graph} is not a loadable ONNX graph: {exc}") from exc
    return session


def resolve_policy(policy: str | Path) -> Path:
    """A policy bundle directory, or the shipped low-level policy of a setting's model name
    (``babyai/key-door`` -> the ``policy/`` directory inside that bundle)."""
    path = Path(policy)
    if (path / "policy.json").is_file():
        return path
    from parl.models.shipped import resolve_bundle

    shipped = resolve_bundle(str(policy)) / "policy"
    if (shipped / "policy.json").is_file():
        return shipped
    raise BundleError(f"{policy} is neither a policy bundle nor a model that ships one")


class PolicyExecutor:
    """Executes abstract actions in a PARL BabyAI env with a low-level policy bundle.

    ``executor(env, action, record=False) -> Execution``, the oracle controller's signature.
    An execution ends when the environment reports the action's effect (the test that judges
    the oracle controller too: :func:`parl.envs.babyai.achieved`), when the policy says ``done``
    for the ``patience``-th time without that effect (it gives up; until then its best other
    move is taken), or after ``max_steps`` primitive steps. A state seen before within one
    execution means the greedy choice led in a circle, so its next best action is taken.
    """

    def __init__(
        self,
        policy: OnnxPolicy | str | Path,
        max_steps: int = MAX_POLICY_STEPS,
        patience: int = STOP_PATIENCE,
        name: str | None = None,
    ) -> None:
        from parl.envs.babyai import OBS_SHAPE, SCHEMA

        self.policy = policy if isinstance(policy, OnnxPolicy) else load_policy(policy)
        if self.policy.kind != "low-level":
            raise BundleError(f"{self.policy.path} is a {self.policy.kind!r} policy, not low-level")
        if self.policy.observation_shape != tuple(OBS_SHAPE):
            raise BundleError(
                f"{self.policy.path} reads observations {list(self.policy.observation_shape)};"
                f" the BabyAI envs give {list(OBS_SHAPE)}"
            )
        if self.policy.vocabulary != list(SCHEMA.vocabulary):
            raise BundleError(f"{self.policy.path} uses another vocabulary than the BabyAI schema")
        for field, value in (("max_steps", max_steps), ("patience", patience)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"{field} must be an integer of at least 1, got {value!r}")
        self.max_steps, self.patience = max_steps, patience
        self.schema = SCHEMA
        self.name = f"policy {name or self.policy.path}"  # what results record
        self.calls = 0
        self.seconds = 0.0

    def __call__(self, env: Any, action: AbstractAction, record: bool = False):
        import time

        from parl.envs.babyai import Execution, achieved, snapshot
        from parl.policies.samples import DONE

        u = env.unwrapped
        tokens = np.asarray([self.schema.tokens(action)], np.int64)
        before = snapshot(u)
        result = Execution(success=False)
        visits: dict[bytes, int] = {}
        stops, gave_up = 0, False
        for _ in range(self.max_steps):
            if achieved(u, action, before):
                break
            t0 = time.perf_counter()
            logits = self.policy.logits(u.last_obs[None].astype(np.float32), tokens)[0]
            self.seconds += time.perf_counter() - t0
            self.calls += 1
            key = u.last_obs.tobytes()
            seen = visits.get(key, 0)
            visits[key] = seen + 1
            ranked = np.argsort(-logits, kind="stable")
            a = int(ranked[min(seen, len(ranked) - 1)])
            if a == DONE:
                stops += 1
                if stops >= self.patience:
                    gave_up = True
                    break
                moves = ranked[ranked != DONE]
                a = int(moves[min(seen, len(moves) - 1)])
            if record:
                result.observations.append(u.last_obs.copy())
            _, _, terminated, truncated, _ = env.step(a)
            result.actions.append(a)
            if terminated or truncated:
                result.terminated, result.truncated = bool(terminated), bool(truncated)
                break
        result.success = achieved(u, action, before)
        if not result.success:
            if result.truncated:
                result.reason = "the step limit ended the episode"
            elif gave_up:
                result.reason = "the policy gave up (done before the action was)"
            elif not result.terminated:
                result.reason = f"the policy ran out of its {self.max_steps} steps"
            else:
                result.reason = "the episode ended"
        return result
