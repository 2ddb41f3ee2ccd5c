"""Behaviour-cloning samples: (observation, condition tokens, target action) triples.

:func:`low_level_samples` cuts the datasets' low-level segments into the samples of the learned
low-level policy: for abstract action ``a`` the condition is ``a``'s tokens, every recorded
observation of its segment is labelled with the controller's primitive action, and the state the
segment ends in is labelled ``done`` (so the policy says itself when an abstract action is over;
an action the controller could not even start, such as a pick-up of an absent object, is
``done`` at once). Supervision: (a), segmented demonstrations and failure trajectories only.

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


def low_level_samples(path: str | Path, limit: int = 0) -> Samples:
    """The low-level policy's samples of a BabyAI dataset (the first ``limit`` trajectories,
    0 = all); the condition tokens are the dataset's action token ids."""
    obs, tokens, targets, traj, kind = [], [], [], [], []
    with Dataset(path) as ds:
        if ds.domain != "babyai":
            raise DatasetError(f"{path}: low-level samples need a BabyAI dataset, not {ds.domain}")
        schema = ds.schema
        verbs = sorted({a.verb for a in schema.actions})
        base = 0
        for f in ds.shards():
            n = int(f.attrs["count"])
            keep = n if not limit else max(0, min(n, limit - base))
            if keep == 0:
                break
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
            base += keep
        info = {"dataset": str(path), "trajectories": base, "collection": ds.config}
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
