"""Feasibility F1 at horizons k ... k+5 on held-out trajectories (the form of the paper's Table 3).

From every state ``s_k`` of a trajectory, the latent ``phi(s_k)`` is rolled forward with the
transition model along the recorded actions; the feasibility of ``a_{k+i}`` predicted from that
rolled latent (``i = 0`` scores ``a_k`` from ``phi(s_k)`` itself) is compared, at ``threshold``,
with the label the environment gave. Column ``k+i`` pools every trajectory and start ``k`` with
``k + i`` inside the trajectory; "all" pools the columns. F1 takes *feasible* as the positive class
(``f1_infeasible`` the other one).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm


class LatentModel(Protocol):
    """What the F1 needs of a model (:class:`parl.planning.onnx_model.OnnxModel` has it)."""

    def encode(self, observations: np.ndarray, *mask: np.ndarray) -> np.ndarray: ...
    def feasibility(self, latents: np.ndarray, actions: np.ndarray, *mask: np.ndarray) -> Any: ...
    def transition(self, latents: np.ndarray, actions: np.ndarray, *mask: np.ndarray) -> Any: ...


class Labelled(Protocol):
    """A trajectory: ``states`` [n + 1, ...], ``actions`` [n, K] token ids, ``feasible`` [n]
    (and in object domains ``object_mask`` [n + 1, N])."""

    states: np.ndarray
    actions: np.ndarray
    feasible: np.ndarray


@dataclass
class Counts:
    """A confusion matrix with feasible as the positive class."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    tn: int = 0

    def add(self, predicted: np.ndarray, label: np.ndarray) -> None:
        p, y = np.asarray(predicted, bool), np.asarray(label, bool)
        self.tp += int((p & y).sum())
        self.fp += int((p & ~y).sum())
        self.fn += int((~p & y).sum())
        self.tn += int((~p & ~y).sum())

    def __iadd__(self, other: Counts) -> Counts:
        self.tp, self.fp = self.tp + other.tp, self.fp + other.fp
        self.fn, self.tn = self.fn + other.fn, self.tn + other.tn
        return self

    @staticmethod
    def _f1(tp: int, fp: int, fn: int) -> float | None:
        return None if tp + fp + fn == 0 else 2 * tp / (2 * tp + fp + fn)

    def to_json(self) -> dict[str, Any]:
        n = self.tp + self.fp + self.fn + self.tn
        return {
            "f1": self._f1(self.tp, self.fp, self.fn),
            "f1_infeasible": self._f1(self.tn, self.fn, self.fp),
            "precision": self.tp / (self.tp + self.fp) if self.tp + self.fp else None,
            "recall": self.tp / (self.tp + self.fn) if self.tp + self.fn else None,
            "accuracy": (self.tp + self.tn) / n if n else None,
            "positives": self.tp + self.fn,
            "negatives": self.fp + self.tn,
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "tn": self.tn,
        }


def _chunk_counts(
    model: LatentModel,
    chunk: list[Labelled],
    max_offset: int,
    threshold: float,
    counts: list[Counts],
) -> None:
    starts = [(t, k) for t, traj in enumerate(chunk) for k in range(len(traj.actions))]
    if not starts:
        return
    obs = np.stack([chunk[t].states[k] for t, k in starts]).astype(np.float32)
    masks = None
    if getattr(chunk[0], "object_mask", None) is not None:  # object domains (the kitchen)
        masks = np.stack([chunk[t].object_mask[k] for t, k in starts]).astype(bool)
    extra = () if masks is None else (masks,)
    latents = model.encode(obs, *extra)
    alive = np.arange(len(starts))
    for i in range(max_offset + 1):
        alive = np.array([j for j in alive if starts[j][1] + i < len(chunk[starts[j][0]].actions)])
        if not len(alive):
            break
        actions = np.stack([chunk[starts[j][0]].actions[starts[j][1] + i] for j in alive])
        labels = np.array([chunk[starts[j][0]].feasible[starts[j][1] + i] for j in alive], bool)
        actions = actions.astype(np.int64)
        m = () if masks is None else (masks[alive],)
        probs = model.feasibility(latents[alive], actions, *m)
        counts[i].add(np.asarray(probs) >= threshold, labels)
        if i < max_offset:
            latents[alive] = model.transition(latents[alive], actions, *m)


def chunks(
    items: Iterable[Any], chunk: int, limit: int | None, desc: str, progress: bool
) -> Iterator[list[Any]]:
    """``items`` (at most ``limit``) in lists of ``chunk``, with a progress bar of items done;
    the last list may be shorter (or empty)."""
    bar = tqdm(total=limit, desc=desc, unit="traj", disable=not progress)
    batch: list[Any] = []
    for n, item in enumerate(items):
        if limit is not None and n >= limit:
            break
        batch.append(item)
        if len(batch) == chunk:
            yield batch
            bar.update(len(batch))
            batch = []
    yield batch
    bar.update(len(batch))
    bar.close()


def feasibility_f1(
    model: LatentModel,
    trajectories: Iterable[Labelled],
    *,
    max_offset: int = 5,
    threshold: float = 0.5,
    chunk: int = 256,
    limit: int | None = None,
    name: str = "",
    progress: bool = False,
) -> dict[str, Any]:
    """The F1 table over ``trajectories`` (at most ``limit``), offsets ``0..max_offset``."""
    counts = [Counts() for _ in range(max_offset + 1)]
    n = 0
    for batch in chunks(trajectories, chunk, limit, f"F1 {name}".strip(), progress):
        _chunk_counts(model, batch, max_offset, threshold, counts)
        n += len(batch)
    pooled = Counts()
    for c in counts:
        pooled += c
    offsets = [{"offset": i, **c.to_json()} for i, c in enumerate(counts)]
    return {
        "name": name,
        "trajectories": n,
        "threshold": threshold,
        "average_f1": pooled.to_json()["f1"],
        "all": pooled.to_json(),
        "offsets": offsets,
    }


class _Retokenised:
    """A trajectory whose action tokens are re-encoded with another schema."""

    def __init__(self, traj: Labelled, encode: Any) -> None:
        self.states, self.feasible = traj.states, traj.feasible
        self.object_mask = getattr(traj, "object_mask", None)
        rows = [encode(tuple(int(t) for t in row)) for row in traj.actions]
        # a trajectory without actions (an exploration prefix of length 0) scores nothing
        self.actions = np.stack(rows) if rows else np.zeros((0, traj.actions.shape[1]), np.int64)


def _retokeniser(source: Any, target: Any, bundle: str) -> Any:
    """Dataset token rows -> the bundle schema's tokens of the same abstract action."""
    from functools import cache

    from parl.errors import BundleError

    @cache
    def encode(row: tuple[int, ...]) -> np.ndarray:
        action = source.decode(list(row))
        if action not in target.action_index:
            raise BundleError(f"{bundle} has no action {action} (in the dataset)")
        return np.asarray(target.tokens(action), np.int64)

    return encode


def bundle_f1(
    bundle_dir: str,
    dataset_dir: str,
    *,
    name: str = "",
    limit: int | None = None,
    max_offset: int = 5,
    threshold: float = 0.5,
    threads: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """:func:`feasibility_f1` of a bundle on a dataset directory of its domain (the dataset's action
    tokens are re-encoded with the bundle's schema, whose vocabulary may be ordered otherwise)."""
    from parl.bundle import load_bundle
    from parl.data import Dataset
    from parl.planning.onnx_model import OnnxModel

    bundle = load_bundle(bundle_dir)
    with Dataset(dataset_dir) as ds:
        encode = _retokeniser(ds.schema, bundle.schema, bundle_dir)
        model = OnnxModel(bundle, threads=threads)
        table = feasibility_f1(
            model,
            (_Retokenised(t, encode) for t in ds.samples()),
            max_offset=max_offset,
            threshold=threshold,
            limit=limit,
            name=name or str(dataset_dir),
            progress=progress,
        )
        table["dataset"] = {"path": str(dataset_dir), **{k: v for k, v in ds.config.items()}}
    table["bundle"] = str(bundle_dir)
    return table
