"""Training data in memory: trajectories re-tokenised to the model's schema, batches of suffixes.

:func:`load_trajectories` reads a :class:`parl.data.Dataset`, discovers the model's
:class:`ActionSchema` from its goals and actions (:func:`parl.language.discover_schema`), maps the
dataset's token ids (:data:`parl.envs.babyai.SCHEMA`) onto it, and labels every schema action in
every stored state (:mod:`parl.training.labels`). :func:`make_batch` cuts a random suffix of each
trajectory and pads them to one length, with masks.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from parl.actions import ActionSchema
from parl.errors import DatasetError
from parl.training.labels import action_codes, feasibility_labels, reachability


@dataclass
class Trajectories:
    """Flat arrays over all trajectories; trajectory ``i`` owns states ``s0[i]:s0[i] + n[i] + 1``.

    ``states`` uint8 [S, 13, 13, 5]; ``labels`` bool [S, n_actions] (every schema action in
    every state); ``reach`` bool [S, 13, 13, 2] (cells the agent can walk to, and can face);
    ``actions`` int64 [A, K] model token ids, ``action_index`` int64 [A] (index into
    ``schema.actions``), ``feasible`` bool [A]; trajectory ``i``'s actions start at ``a0[i]``.
    """

    schema: ActionSchema
    states: np.ndarray
    labels: np.ndarray
    reach: np.ndarray
    actions: np.ndarray
    action_index: np.ndarray
    feasible: np.ndarray
    s0: np.ndarray
    a0: np.ndarray
    n: np.ndarray

    def __len__(self) -> int:
        return len(self.n)


def dataset_hash(path: str | Path) -> str:
    """sha256 over a dataset directory's meta.json and shard files (or one shard file)."""
    path = Path(path)
    files = (
        sorted(p for p in path.iterdir() if p.is_file() and not p.name.startswith("."))
        if path.is_dir()
        else [path]
    )
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode())
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def discover(dataset) -> ActionSchema:
    """The model schema: concept discovery over the dataset's goals and actions."""
    from parl.language import discover_schema

    rows = {tuple(r) for r in dataset.column("action").reshape(-1, dataset.schema.max_tokens)}
    rows |= {tuple(r) for r in dataset.column("goal").reshape(-1, dataset.schema.max_tokens)}
    actions = sorted({dataset.schema.decode(r) for r in rows}, key=str)
    return discover_schema([[a] for a in actions], max_tokens=dataset.schema.max_tokens)


def check_vocabulary(schema: ActionSchema, expected: list[str], where: str) -> None:
    """Raise :class:`DatasetError` when ``schema``'s words are not ``expected`` (if given)."""
    found = list(schema.vocabulary)
    if expected and found != list(expected):
        missing = [w for w in expected if w not in found]
        extra = [w for w in found if w not in expected]
        raise DatasetError(
            f"{where} has vocabulary {found}, the config expects {list(expected)}"
            f" (missing: {missing or 'none'}; unexpected: {extra or 'none'}; or another order)"
        )


def load_trajectories(
    path: str | Path, schema: ActionSchema | None = None, limit: int = 0
) -> Trajectories:
    """Read the dataset at ``path`` into memory under ``schema`` (discovered when ``None``)."""
    from parl.data.dataset import Dataset

    with Dataset(path) as ds:
        if schema is None:
            schema = discover(ds)
        codes = action_codes(schema)
        index = schema.action_index
        remap: dict[tuple[int, ...], tuple[list[int], int]] = {}
        states, labels, reach, actions, aidx, feas, s0, a0, ns = ([] for _ in range(9))
        ns_states = na = 0
        for j, sample in enumerate(ds.samples()):
            if limit and j >= limit:
                break
            n = len(sample.actions)
            if n == 0:
                continue
            for row in map(tuple, sample.actions):
                if row not in remap:
                    action = ds.schema.decode(row)
                    if action not in index:
                        raise DatasetError(
                            f"{path}: action {action} is outside the model's schema"
                            f" (vocabulary {list(schema.vocabulary)})"
                        )
                    remap[row] = (schema.tokens(action), index[action])
                tokens, k = remap[row]
                actions.append(tokens)
                aidx.append(k)
            st = sample.states.astype(np.uint8)
            states.append(st)
            labels.append(np.stack([feasibility_labels(s, codes) for s in st]))
            reach.append(np.stack([np.stack(reachability(s), axis=-1) for s in st]))
            feas.append(sample.feasible.astype(bool))
            s0.append(ns_states)
            a0.append(na)
            ns.append(n)
            ns_states += n + 1
            na += n
    if not ns:
        raise DatasetError(f"{path} holds no trajectory with an action")
    return Trajectories(
        schema=schema,
        states=np.concatenate(states),
        labels=np.concatenate(labels),
        reach=np.concatenate(reach),
        actions=np.asarray(actions, np.int64),
        action_index=np.asarray(aidx, np.int64),
        feasible=np.concatenate(feas),
        s0=np.asarray(s0, np.int64),
        a0=np.asarray(a0, np.int64),
        n=np.asarray(ns, np.int64),
    )


def concat(parts: list[Trajectories]) -> Trajectories:
    """One :class:`Trajectories` of several loaded under the same schema, in order."""
    first = parts[0]
    if any(p.schema != first.schema for p in parts):
        raise DatasetError("datasets trained on together must share one action schema")
    s_shift = np.cumsum([0] + [len(p.states) for p in parts[:-1]])
    a_shift = np.cumsum([0] + [len(p.actions) for p in parts[:-1]])
    return Trajectories(
        schema=first.schema,
        states=np.concatenate([p.states for p in parts]),
        labels=np.concatenate([p.labels for p in parts]),
        reach=np.concatenate([p.reach for p in parts]),
        actions=np.concatenate([p.actions for p in parts]),
        action_index=np.concatenate([p.action_index for p in parts]),
        feasible=np.concatenate([p.feasible for p in parts]),
        s0=np.concatenate([p.s0 + k for p, k in zip(parts, s_shift, strict=True)]),
        a0=np.concatenate([p.a0 + k for p, k in zip(parts, a_shift, strict=True)]),
        n=np.concatenate([p.n for p in parts]),
    )


def allowed_actions(schema: ActionSchema, withhold: list[str]) -> np.ndarray:
    """Indices of the schema actions that name no withheld concept combination ("red key").

    A withheld combination is absent from every training scene, so labelling its actions would
    teach "always infeasible" instead of composing the concepts; they are never asked about.
    """
    combos = [frozenset(c.split()) for c in withhold]
    return np.asarray(
        [i for i, a in enumerate(schema.actions) if not any(c <= a.args[0] for c in combos)],
        np.int64,
    )


def split(num: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A fixed random (train, validation) split of trajectory indices."""
    perm = np.random.default_rng([seed, 7]).permutation(num)
    n_val = int(round(num * val_fraction))
    if val_fraction > 0:
        n_val = max(1, min(n_val, num - 1))
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


@dataclass
class Batch:
    """Padded suffixes of B trajectories, T actions at most.

    ``states`` uint8 [B, T + 1, 13, 13, 5]; ``actions`` int64 [B, T, K]; ``feasible`` bool
    [B, T]; ``step_mask`` bool [B, T] (a real action); ``state_mask`` bool [B, T + 1] (a state
    the rolled latent reaches: the start and the state after each feasible step);
    ``dense_actions`` int64 [B, T + 1, D, K] and ``dense_labels`` bool [B, T + 1, D]; ``reach``
    bool [B, T + 1, 13, 13, 2]; ``start`` [B] the suffix starts.
    """

    states: np.ndarray
    actions: np.ndarray
    feasible: np.ndarray
    step_mask: np.ndarray
    state_mask: np.ndarray
    dense_actions: np.ndarray
    dense_labels: np.ndarray
    reach: np.ndarray
    start: np.ndarray


def make_batch(
    data: Trajectories,
    rows: np.ndarray,
    rng: np.random.Generator | None,
    max_suffix: int,
    dense: int,
    every_action: bool = False,
    choices: np.ndarray | None = None,
) -> Batch:
    """Cut a suffix of each trajectory in ``rows`` (random when ``rng``, else the whole one).

    ``dense`` extra actions per state are drawn at random (among the action indices ``choices``,
    by default all), or with ``every_action`` all schema actions in order.
    """
    n = data.n[rows]
    start = np.zeros(len(rows), np.int64) if rng is None else rng.integers(0, n)
    length = np.minimum(n - start, max_suffix)
    B, T = len(rows), int(length.max())
    K = data.actions.shape[1]
    table = np.asarray(data.schema.token_table, np.int64)
    states = np.zeros((B, T + 1, *data.states.shape[1:]), np.uint8)
    actions = np.zeros((B, T, K), np.int64)
    feasible = np.zeros((B, T), bool)
    step_mask = np.zeros((B, T), bool)
    state_mask = np.zeros((B, T + 1), bool)
    n_dense = len(table) if every_action else max(dense, 0)
    dense_idx = np.zeros((B, T + 1, n_dense), np.int64)
    dense_labels = np.zeros((B, T + 1, n_dense), bool)
    all_labels = np.zeros((B, T + 1, len(table)), bool)
    reach = np.zeros((B, T + 1, *data.reach.shape[1:]), bool)
    for b, (r, k, m) in enumerate(zip(rows, start, length, strict=True)):
        s, a = data.s0[r] + k, data.a0[r] + k
        states[b, : m + 1] = data.states[s : s + m + 1]
        all_labels[b, : m + 1] = data.labels[s : s + m + 1]
        reach[b, : m + 1] = data.reach[s : s + m + 1]
        actions[b, :m] = data.actions[a : a + m]
        feasible[b, :m] = data.feasible[a : a + m]
        step_mask[b, :m] = True
        ok = np.cumprod(feasible[b, :m]).astype(bool)
        state_mask[b, 0] = True
        state_mask[b, 1 : m + 1] = ok
    if every_action:
        dense_idx = np.broadcast_to(np.arange(n_dense), (B, T + 1, n_dense))
        dense_labels = all_labels
    elif n_dense:
        draw = rng if rng is not None else np.random.default_rng(0)
        pool = np.arange(len(table)) if choices is None else np.asarray(choices)
        dense_idx = pool[draw.integers(0, len(pool), size=(B, T + 1, n_dense))]
        dense_labels = np.take_along_axis(all_labels, dense_idx, axis=2)
    return Batch(
        states=states,
        actions=actions,
        feasible=feasible,
        step_mask=step_mask,
        state_mask=state_mask,
        dense_actions=table[dense_idx],
        dense_labels=dense_labels,
        reach=reach,
        start=start,
    )
