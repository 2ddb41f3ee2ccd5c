"""How well a model ranks every abstract action, on datasets that label all of them (the kitchen).

Beam search keeps the best-scored actions at each node, so what matters to it is the order of the
feasibility scores over the whole schema, not one threshold. From each state ``s_k`` of a
demonstration, ``phi(s_k)`` is rolled along the recorded actions; at offset ``i`` every schema
action is scored from the rolled latent and compared with the simulator's labels of ``s_{k+i}``:

* ``top_k_recall``: the share of the ``k`` best-scored actions that are feasible, ``k`` the number
  of feasible actions (1.0 when the feasible ones are exactly the top of the ranking);
* ``top_1``: whether the best-scored action is feasible;
* ``auc``: the probability that a feasible action scores above an infeasible one (0.5 = chance).

Each is a mean over the states (states with no feasible action are skipped), per offset and pooled.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from parl.errors import DatasetError


class RankedModel(Protocol):
    """What the ranking needs of a model (:class:`parl.planning.onnx_model.OnnxModel`)."""

    def encode(self, observations: np.ndarray, masks: np.ndarray | None = None) -> np.ndarray: ...
    def feasibility_all(self, latents: np.ndarray, masks: np.ndarray | None = None) -> Any: ...
    def transition(self, latents: np.ndarray, actions: np.ndarray, masks: Any = None) -> Any: ...


class AllLabelled(Protocol):
    """A trajectory: ``states`` [n + 1, ...], ``object_mask`` [n + 1, N], ``actions`` [n, K]
    token ids and ``labels`` [n + 1, A] (the feasibility of every action, in the model's order)."""

    states: np.ndarray
    object_mask: np.ndarray
    actions: np.ndarray
    labels: np.ndarray


def state_scores(scores: np.ndarray, labels: np.ndarray) -> tuple[float, float, float] | None:
    """(top-k recall, top-1, AUC) of one state's scores ``[A]`` against its labels ``[A]``; None
    when no action is feasible. AUC is 1.0 when every action is feasible."""
    labels = np.asarray(labels, bool)
    k = int(labels.sum())
    if k == 0:
        return None
    order = np.argsort(-scores, kind="stable")
    recall = float(labels[order[:k]].mean())
    top1 = float(labels[order[0]])
    neg = len(labels) - k
    if neg == 0:
        return recall, top1, 1.0
    ranks = np.empty(len(scores))
    ranks[np.argsort(scores, kind="stable")] = np.arange(1, len(scores) + 1)
    auc = (ranks[labels].sum() - k * (k + 1) / 2) / (k * neg)
    return recall, top1, float(auc)


@dataclass
class _Means:
    rows: list[tuple[float, float, float]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        if not self.rows:
            return {"states": 0, "top_k_recall": None, "top_1": None, "auc": None}
        a = np.asarray(self.rows)
        r, t, u = (float(x) for x in a.mean(0))
        return {"states": len(a), "top_k_recall": r, "top_1": t, "auc": u}


def _chunk(model: RankedModel, chunk: list[AllLabelled], max_offset: int, means: list) -> None:
    starts = [(t, k) for t, traj in enumerate(chunk) for k in range(len(traj.states))]
    if not starts:
        return
    obs = np.stack([chunk[t].states[k] for t, k in starts]).astype(np.float32)
    masks = np.stack([chunk[t].object_mask[k] for t, k in starts]).astype(bool)
    latents = model.encode(obs, masks)
    alive = np.arange(len(starts))
    for i in range(max_offset + 1):
        alive = np.array(
            [j for j in alive if starts[j][1] + i < len(chunk[starts[j][0]].states)], np.int64
        )
        if not len(alive):
            break
        scores = np.asarray(model.feasibility_all(latents[alive], masks[alive]))
        for row, j in zip(scores, alive, strict=True):
            t, k = starts[j]
            got = state_scores(row, chunk[t].labels[k + i])
            if got is not None:
                means[i].rows.append(got)
        if i == max_offset:
            break
        go = np.array([j for j in alive if starts[j][1] + i < len(chunk[starts[j][0]].actions)])
        if not len(go):
            break
        actions = np.stack([chunk[starts[j][0]].actions[starts[j][1] + i] for j in go])
        latents[go] = model.transition(latents[go], actions.astype(np.int64), masks[go])
        alive = go


def action_ranking(
    model: RankedModel,
    trajectories: Iterable[AllLabelled],
    *,
    max_offset: int = 3,
    chunk: int = 64,
    limit: int | None = None,
    name: str = "",
    progress: bool = False,
) -> dict[str, Any]:
    """The ranking measures over ``trajectories`` (at most ``limit``), offsets ``0..max_offset``."""
    from parl.eval.f1 import chunks

    means = [_Means() for _ in range(max_offset + 1)]
    n = 0
    for batch in chunks(trajectories, chunk, limit, f"ranking {name}".strip(), progress):
        _chunk(model, batch, max_offset, means)
        n += len(batch)
    pooled = _Means([r for m in means for r in m.rows])
    return {
        "name": name,
        "trajectories": n,
        "all": pooled.to_json(),
        "offsets": [{"offset": i, **m.to_json()} for i, m in enumerate(means)],
    }


@dataclass(frozen=True)
class _Demonstration:
    states: np.ndarray
    object_mask: np.ndarray
    actions: np.ndarray
    labels: np.ndarray


def bundle_ranking(
    bundle_dir: str,
    dataset_dir: str,
    *,
    name: str = "",
    limit: int | None = None,
    max_offset: int = 3,
    threads: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """:func:`action_ranking` of a bundle on the demonstrations (not the failure trajectories) of a
    dataset that labels every action; actions and labels are mapped to the bundle's schema."""
    from parl.bundle import load_bundle
    from parl.data import Dataset
    from parl.errors import BundleError
    from parl.planning.onnx_model import OnnxModel

    bundle = load_bundle(bundle_dir)
    with Dataset(dataset_dir) as ds:
        if ds.domain != "kitchen":
            raise DatasetError(
                f"{dataset_dir} is a {ds.domain} dataset; the ranking needs the feasibility"
                " labels of every action that kitchen datasets store"
            )
        missing = [a for a in ds.schema.actions if a not in bundle.schema.action_index]
        if missing or len(ds.schema.actions) != len(bundle.schema.actions):
            raise BundleError(
                f"{bundle_dir} and {dataset_dir} have different action schemas"
                f" ({len(bundle.schema.actions)} and {len(ds.schema.actions)} actions)"
            )
        order = np.array([ds.schema.action_index[a] for a in bundle.schema.actions])
        model = OnnxModel(bundle, threads=threads)

        def demonstrations() -> Iterable[_Demonstration]:
            for traj in ds:
                if traj.failure:
                    continue
                tokens = [bundle.schema.tokens(a) for a in traj.actions]
                yield _Demonstration(
                    np.asarray(traj.states, np.float32),
                    np.asarray(traj.object_mask, bool),
                    np.asarray(tokens, np.int64).reshape(len(tokens), -1),
                    np.asarray(traj.labels, bool)[:, order],
                )

        table = action_ranking(
            model,
            demonstrations(),
            max_offset=max_offset,
            limit=limit,
            name=name or str(dataset_dir),
            progress=progress,
        )
    table["bundle"] = str(bundle_dir)
    table["dataset"] = str(dataset_dir)
    return table
