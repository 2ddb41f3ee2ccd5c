"""Behaviour-cloning samples: (observation, condition tokens, target action) triples.

:func:`low_level_samples` cuts the datasets' low-level segments into the samples of the learned
low-level policy: for abstract action ``a`` the condition is ``a``'s tokens, every recorded
observation of its segment is labelled with the controller's primitive action, and the state the
segment ends in is labelled ``done`` (so the policy says itself when an abstract action is over;
an action the controller could not even start, such as a pick-up of an absent object, is
``done`` at once). Supervision: (a), segmented demonstrations and failure trajectories; with
``stop_actions > 0`` also (b): at each segment's first state (and at ``stop_states - 1`` more of
its states, drawn) that many actions on objects of the scene that the environment's rules
(:func:`parl.envs.babyai.rules.feasibility`) find infeasible there are labelled ``done`` at once,
so the policy gives up on an action it cannot carry out (a key behind a locked door) instead of
wandering, also once it has moved.

Samples are split by trajectory (:func:`split_by_trajectory`), so validation states come from
scenes the policy was not trained on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from minigrid.core.actions import Actions

from parl.data.dataset import Dataset
from parl.envs.babyai.rules import DOOR, action_codes, feasibility
from parl.errors import DatasetError

#: minigrid's primitive actions, in index order.
PRIMITIVE_ACTIONS = tuple(a.name for a in Actions)

#: The primitive action a low-level policy emits when its abstract action is over.
DONE = int(Actions.done)


@dataclass
class Samples:
    """Flat sample arrays; ``trajectory[i]`` is sample ``i``'s trajectory (for the split) and
    ``kind[i]`` an index into ``kinds`` (what the per-kind accuracy groups by)."""

    observations: np.ndarray  # uint8 [N, H, W, C]
    tokens: np.ndarray  # int64 [N, K]
    targets: np.ndarray  # int64 [N]
    trajectory: np.ndarray  # int64 [N]
    kind: np.ndarray  # int64 [N]
    kinds: list[str]
    vocabulary: list[str]
    num_actions: int
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.targets)

    def take(self, rows: np.ndarray) -> Samples:
        return Samples(
            self.observations[rows],
            self.tokens[rows],
            self.targets[rows],
            self.trajectory[rows],
            self.kind[rows],
            self.kinds,
            self.vocabulary,
            self.num_actions,
            self.info,
        )


def split_by_trajectory(
    samples: Samples, val_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Sample rows of the training and the validation trajectories (a seeded draw)."""
    ids = np.unique(samples.trajectory)
    n_val = max(1, int(round(len(ids) * val_fraction))) if val_fraction > 0 else 0
    val_ids = np.random.default_rng([seed, 7]).permutation(ids)[:n_val]
    is_val = np.isin(samples.trajectory, val_ids)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _infeasible_in_scene(state: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Indices of the actions on an object of ``state``'s scene (a door for ``open``, another
    object for ``pick-up``) that the rules find infeasible there."""
    present = {(int(t), int(c)) for t, c in state[..., :2].reshape(-1, 2)}
    in_scene = np.array(
        [(int(t), int(c)) in present and bool(o) == (t == DOOR) for o, c, t in codes], bool
    )
    return np.flatnonzero(in_scene & ~feasibility(state, codes))


def low_level_samples(
    path: str | Path, limit: int = 0, stop_actions: int = 0, seed: int = 0, stop_states: int = 1
) -> Samples:
    """The low-level policy's samples of a BabyAI dataset (the first ``limit`` trajectories,
    0 = all); the condition tokens are the dataset's action token ids. ``stop_actions``
    infeasible actions (drawn with ``seed``) are labelled ``done`` at each segment's start and
    at ``stop_states - 1`` more of its states."""
    obs, tokens, targets, traj, kind = [], [], [], [], []
    rng = np.random.default_rng([seed, 11])
    with Dataset(path) as ds:
        if ds.domain != "babyai":
            raise DatasetError(f"{path}: low-level samples need a BabyAI dataset, not {ds.domain}")
        schema = ds.schema
        verbs = sorted({a.verb for a in schema.actions})
        table = np.asarray(schema.token_table, np.int64)
        table_verbs = np.array([verbs.index(a.verb) for a in schema.actions], np.int64)
        codes = action_codes(schema) if stop_actions else None
        read = 0
        for f, keep, base in ds.prefix(limit):
            read = base + keep
            ao, lo = f["action_offset"][: keep + 1], f["low_offset"][: keep + 1]
            states = f["state"][: int(ao[keep]) + keep]
            segment = f["segment"][: int(ao[keep]) + keep]
            actions = f["action"][: int(ao[keep])]
            low_obs = f["low_observation"][: int(lo[keep])]
            low_act = f["low_action"][: int(lo[keep])].astype(np.int64)
            verb_ids = np.array(
                [verbs.index(schema.decode(row).verb) for row in actions], dtype=np.int64
            )
            for j in range(keep):
                for i in range(int(ao[j]), int(ao[j + 1])):
                    row = i + j  # this trajectory's state and segment rows start at ao[j] + j
                    a, b = int(lo[j] + segment[row]), int(lo[j] + segment[row + 1])
                    m = b - a
                    obs.append(low_obs[a:b])
                    targets.append(low_act[a:b])
                    obs.append(states[row + 1][None])  # the state the segment ends in: done
                    targets.append(np.array([DONE], np.int64))
                    tokens.append(np.repeat(actions[i][None], m + 1, 0))
                    traj.append(np.full(m + 1, base + j, np.int64))
                    kind.append(np.full(m + 1, verb_ids[i], np.int64))
                    if codes is not None:
                        labelled = [states[row]]
                        if stop_states > 1 and m > 1:
                            more = rng.choice(m - 1, min(stop_states - 1, m - 1), False)
                            labelled += list(low_obs[a + 1 + np.sort(more)])
                        for state in labelled:
                            infeasible = _infeasible_in_scene(state, codes)
                            if not len(infeasible):
                                continue
                            n = min(stop_actions, len(infeasible))
                            pick = rng.choice(infeasible, n, False)
                            obs.append(np.repeat(state[None], n, 0))
                            targets.append(np.full(n, DONE, np.int64))
                            tokens.append(table[pick])
                            traj.append(np.full(n, base + j, np.int64))
                            kind.append(table_verbs[pick])
        info = {"dataset": str(path), "trajectories": read, "collection": ds.config}
        vocabulary = list(schema.vocabulary)
    if not targets:
        raise DatasetError(f"{path} has no abstract actions to learn from")
    return Samples(
        np.concatenate(obs),
        np.concatenate(tokens).astype(np.int64),
        np.concatenate(targets),
        np.concatenate(traj),
        np.concatenate(kind),
        verbs,
        vocabulary,
        len(PRIMITIVE_ACTIONS),
        info,
    )
