"""The reference beam search, in numpy: the specification the Rust core must reproduce exactly.

Written eagerly and plainly: at each depth every (beam node, action) pair gets a feasibility *and*
a next latent (batches of at most ``max_batch``, in pair order), then the children are pruned.
Child score = min(parent score, feasibility); a child whose action satisfies the goal is a finished
candidate (if its score is above 0); the ``beam_width`` best unfinished children survive, ranked by
score, then pair order (parent's beam position, action index). The result: among finished plans
scoring at least ``accept_threshold`` the shortest (then highest score), otherwise the highest
score (then shortest); ties go to the first found. Unless ``exhaustive``, the search stops once no
deeper plan can change that result, and drops the surviving children that score at most the best
finished plan (exact pruning, unless ``prune`` is off: none of their descendants can win). With
``dedupe``, a beam node whose feasibility signature (the scored actions above 0.5) was already
reached at a score at least as high, by an earlier node in beam order or at a shallower depth, is
dropped before its children and goal candidates are made. With ``distinct_actions``, a child whose
action is already on its node's path is never made; with ``first_action_floor``, neither is a first
action scoring below it. Feasibilities within :data:`ROUNDING`
outside [0, 1] are clamped; NaN or anything further is an error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Batched = Callable[[np.ndarray, np.ndarray, np.ndarray | None], np.ndarray]


@dataclass(frozen=True)
class ReferenceResult:
    actions: list[int]
    scores: list[float]
    score: float
    evaluations: int
    transitions: int


def _chunked(fn: Batched, latents, actions, masks, max_batch: int) -> np.ndarray:
    outs = []
    for i in range(0, len(latents), max_batch):
        m = None if masks is None else masks[i : i + max_batch]
        outs.append(fn(latents[i : i + max_batch], actions[i : i + max_batch], m))
    return np.concatenate(outs)


#: How far outside [0, 1] a feasibility may stray by float rounding; such values are clamped.
ROUNDING = np.float32(1e-5)


def _probabilities(feas: np.ndarray, pairs) -> np.ndarray:
    """``feas`` as float32 clamped to [0, 1]; ValueError for NaN or a value further outside."""
    feas = np.asarray(feas, np.float32)
    bad = np.isnan(feas) | (feas < -ROUNDING) | (feas > 1 + ROUNDING)
    if bad.any():
        p = int(np.argmax(bad))
        raise ValueError(f"feasibility {feas[p]} for action {pairs[p][1]} is not a probability")
    return np.clip(feas, np.float32(0.0), np.float32(1.0))


def _duplicates(beam, pairs, feas, num_actions: int, closed: dict) -> list[bool]:
    """Which beam nodes repeat a signature already reached at least as well; records new ones."""
    signatures = np.zeros((len(beam), num_actions), bool)
    for (b, a), f in zip(pairs, feas, strict=True):
        signatures[b, a] = f > 0.5
    out = []
    for b, node in enumerate(beam):
        key, score = signatures[b].tobytes(), node[0]
        seen = closed.get(key)
        out.append(seen is not None and seen >= score)
        if not out[-1]:
            closed[key] = score
    return out


def reference_plan(
    feasibility: Batched,
    transition: Batched,
    token_table: np.ndarray,
    latent: np.ndarray,
    goal: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    exclude: tuple[int, ...] = (),
    beam_width: int = 16,
    horizon: int = 8,
    max_batch: int = 256,
    transition_batch: int = 256,
    accept_threshold: float = 0.5,
    exhaustive: bool = False,
    dedupe: bool = False,
    prune: bool = True,
    distinct_actions: bool = False,
    first_action_floor: float = 0.0,
    feasibility_all: Callable[[np.ndarray, np.ndarray | None], np.ndarray] | None = None,
) -> ReferenceResult:
    """Plan from one root latent; ``goal[i]`` says whether action ``i`` satisfies the goal.

    With ``feasibility_all`` (a bundle's all-actions graph: latents, masks -> ``[n, actions]``)
    a pair's feasibility is its node's row at the action, as the Rust search scores such a
    bundle; the search is otherwise the same."""
    num_actions = len(token_table)
    beam = [(np.float32(1.0), [], [], latent)]  # (score, actions, step scores, latent)
    finished: list[tuple[np.float32, list[int], list[float]]] = []
    closed: dict[bytes, np.float32] = {}  # feasibility signature -> best score reached with
    evaluations = transitions = 0
    for depth in range(1, horizon + 1):
        allowed = [a for a in range(num_actions) if depth > 1 or a not in exclude]
        pairs = [(b, a) for b in range(len(beam)) for a in allowed]
        if not pairs:
            break
        latents = np.stack([beam[b][3] for b, _ in pairs]).astype(np.float32)
        actions = token_table[[a for _, a in pairs]]
        masks = None if mask is None else np.repeat(mask[None], len(pairs), axis=0)
        if feasibility_all is None:
            raw = _chunked(feasibility, latents, actions, masks, max_batch)
        else:
            nodes = np.stack([node[3] for node in beam]).astype(np.float32)
            node_masks = None if mask is None else np.repeat(mask[None], len(beam), axis=0)
            rows = feasibility_all(nodes, node_masks)
            raw = np.asarray([rows[b, a] for b, a in pairs], np.float32)
        feas = _probabilities(raw, pairs)
        evaluations += len(pairs)
        last = depth == horizon
        if not last:  # eager: every child rolled forward before pruning
            nexts = _chunked(transition, latents, actions, masks, transition_batch)
            transitions += len(pairs)
        duplicate = _duplicates(beam, pairs, feas, num_actions, closed) if dedupe else None
        children = []
        for p, (b, a) in enumerate(pairs):
            f = np.float32(feas[p])
            if duplicate is not None and duplicate[b]:
                continue
            if distinct_actions and a in beam[b][1]:
                continue
            if depth == 1 and f < np.float32(first_action_floor):
                continue
            score = min(beam[b][0], f)
            plan_actions, plan_scores = beam[b][1] + [a], beam[b][2] + [float(f)]
            if goal[a]:
                if score > 0:
                    finished.append((score, plan_actions, plan_scores))
            else:
                children.append((score, p, plan_actions, plan_scores))
        children.sort(key=lambda c: (-c[0], c[1]))
        children = children[:beam_width]
        accepted = any(s >= accept_threshold for s, _, _ in finished)
        if prune and not exhaustive:  # exact pruning: no descendant of these can beat the best plan
            best = max([s for s, _, _ in finished], default=np.float32(0.0))
            children = [c for c in children if c[0] > best]
        if last or not children or (not exhaustive and accepted):
            break
        beam = [(s, acts, scs, nexts[p]) for s, p, acts, scs in children]
    if not finished:
        return ReferenceResult([], [], 0.0, evaluations, transitions)
    accepted = [f for f in finished if f[0] >= accept_threshold]
    if accepted:
        best_plan = min(accepted, key=lambda f: (len(f[1]), -f[0]))
    else:
        best_plan = min(finished, key=lambda f: (-f[0], len(f[1])))
    score, plan_actions, plan_scores = best_plan
    return ReferenceResult(plan_actions, plan_scores, float(score), evaluations, transitions)
