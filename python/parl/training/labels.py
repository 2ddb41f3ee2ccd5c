"""Feasibility labels of every abstract action in a stored BabyAI observation.

The dataset labels only the actions that were executed (the plan's, and one infeasible action at
the end of each failure trajectory), while the planner asks about every action in every state it
reaches. The labels are the BabyAI rules (:mod:`parl.envs.babyai.rules`) applied to the stored
observation, so they say what the oracle controller would do; picking up what is already carried
is labelled infeasible (``(pick-up X)`` twice in a row was in 57% of the plans of a model trained
with that no-op counted as feasible). The training data reads them under these names.
"""

from __future__ import annotations

from parl.envs.babyai.rules import action_codes, reachability
from parl.envs.babyai.rules import feasibility as feasibility_labels

__all__ = ["action_codes", "feasibility_labels", "reachability"]
