"""Feasibility F1 at offsets k .. k+i on a constructed case, and on a collected dataset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from parl.eval.f1 import Counts, feasibility_f1


@dataclass
class Traj:
    states: np.ndarray
    actions: np.ndarray
    feasible: np.ndarray


class Counter:
    """latent = the state's value; the transition adds 2 (a model that runs ahead of time);
    feasible iff the latent is below 2."""

    def encode(self, obs):
        return np.asarray(obs, np.float32).reshape(len(obs), 1).copy()

    def feasibility(self, latents, actions):
        assert actions.dtype == np.int64 and actions.shape == (len(latents), 4)
        return (latents[:, 0] < 2).astype(np.float32)

    def transition(self, latents, actions):
        return latents + 2


def traj(labels: list[bool]) -> Traj:
    n = len(labels)
    return Traj(
        states=np.arange(n + 1, dtype=np.float32)[:, None],
        actions=np.ones((n, 4), np.int64),
        feasible=np.array(labels),
    )


def test_f1_by_offset_on_a_constructed_case() -> None:
    # starts k = 0, 1, 2 of labels [T, T, F]; the rolled latent at offset i is k + 2i
    # offset 0: latents 0, 1, 2 -> T, T, F vs T, T, F: tp 2, tn 1
    # offset 1: latents 2, 3 -> F, F vs a1 = T, a2 = F: fn 1, tn 1
    # offset 2: latent 4 -> F vs a2 = F: tn 1
    table = feasibility_f1(Counter(), [traj([True, True, False])], max_offset=3)
    off = table["offsets"]
    assert [(o["tp"], o["fp"], o["fn"], o["tn"]) for o in off] == [
        (2, 0, 0, 1),
        (0, 0, 1, 1),
        (0, 0, 0, 1),
        (0, 0, 0, 0),
    ]
    assert off[0]["f1"] == 1.0 and off[0]["f1_infeasible"] == 1.0
    assert off[1]["f1"] == 0.0 and off[1]["recall"] == 0.0
    assert off[2]["f1"] is None and off[2]["negatives"] == 1
    assert table["average_f1"] == pytest.approx(0.8)  # pooled: tp 2, fn 1
    assert table["trajectories"] == 1


def test_chunking_and_limit_do_not_change_the_counts() -> None:
    rng = np.random.default_rng(0)
    data = [traj(list(rng.random(rng.integers(1, 9)) < 0.7)) for _ in range(40)]
    whole = feasibility_f1(Counter(), data, chunk=256)
    pieces = feasibility_f1(Counter(), data, chunk=3)
    assert whole == pieces
    total = sum(len(t.actions) for t in data)
    assert whole["offsets"][0]["positives"] + whole["offsets"][0]["negatives"] == total
    first = feasibility_f1(Counter(), data, limit=5)
    assert first == feasibility_f1(Counter(), data[:5])


def test_counts_add() -> None:
    c = Counts()
    c.add(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool))
    assert (c.tp, c.fp, c.fn, c.tn) == (1, 1, 1, 1)
    assert c.to_json()["f1"] == 0.5 and c.to_json()["accuracy"] == 0.5


def test_dataset_tokens_are_reencoded_for_a_bundle_vocabulary() -> None:
    from parl.actions import AbstractAction, ActionSchema
    from parl.envs.babyai import SCHEMA
    from parl.eval.f1 import _retokeniser

    other = ActionSchema.build(
        categories={
            "color": ["yellow", "red", "green", "blue", "purple", "grey"],
            "type": ["door", "key", "ball", "box"],
        },
        verbs={
            "open": [["color", ("type", ["door"])]],
            "pick-up": [["color", ("type", ["key", "ball", "box"])]],
        },
    )
    assert other.vocabulary != SCHEMA.vocabulary
    encode = _retokeniser(SCHEMA, other, "b")
    for action in SCHEMA.actions:
        row = tuple(SCHEMA.tokens(action))
        assert other.decode(list(encode(row))) == action
    assert tuple(encode(tuple(SCHEMA.tokens(AbstractAction.of("open", ["red", "door"]))))) == tuple(
        other.tokens(AbstractAction.of("open", ["red", "door"]))
    )


def test_a_trajectory_without_actions_is_skipped_after_reencoding() -> None:
    from parl.eval.f1 import _Retokenised

    empty = _Retokenised(traj([]), lambda row: np.asarray(row, np.int64))
    assert empty.actions.shape == (0, 4)
    with_empty = feasibility_f1(Counter(), [traj([True, True, False]), empty], max_offset=3)
    alone = feasibility_f1(Counter(), [traj([True, True, False])], max_offset=3)
    assert with_empty["offsets"] == alone["offsets"]
