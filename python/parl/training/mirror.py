"""Mirror augmentation for the kitchens: the scene reflected along the counters (x -> -x; the
kitchen frame is centred on x = 0) with the words ``left-counter`` and ``right-counter`` swapped
is another valid kitchen, with the same outcomes for the mirrored actions.

It shows the models the cabinet on the right and the shelf on the left, which the training
layouts never do (the held-out layouts of the new-environment split do): they must tell the
two apart by their shape rather than by their side. No label is involved; left and right are
the only words that a reflection changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parl.actions import ActionSchema

LEFT, RIGHT = "left-counter", "right-counter"


@dataclass(frozen=True)
class Mirror:
    """``tokens``: word id -> the mirrored word id; ``actions``: action index -> the index of
    the mirrored action (both involutions)."""

    tokens: np.ndarray
    actions: np.ndarray

    @classmethod
    def of(cls, schema: ActionSchema) -> Mirror:
        vocab = list(schema.vocabulary)
        tokens = np.arange(len(vocab))
        if LEFT in vocab and RIGHT in vocab:
            left, right = vocab.index(LEFT), vocab.index(RIGHT)
            tokens[left], tokens[right] = right, left
        table = np.asarray(schema.token_table, np.int64)
        index = {tuple(row): i for i, row in enumerate(table.tolist())}
        actions = np.asarray([index[tuple(row)] for row in tokens[table].tolist()], np.int64)
        return cls(tokens, actions)

    @staticmethod
    def clouds(points: np.ndarray) -> np.ndarray:
        """``points`` [..., 6] (xyz + rgb) reflected in x (a copy)."""
        out = np.array(points, copy=True)
        out[..., 0] *= -1
        return out
