"""Sink: place the <colour> <type> in the sink, which may be occupied.

* **Mission**: "place the blue mug in the sink"; the goal ``(place blue mug sink)``.
* **Scene**: 2-4 objects, a random subset of them starting in the sink
  (:mod:`parl.envs.kitchen.scene`).
* **Task**: a target object not in the sink (one of ``require`` if given) whose shortest plan
  has at most 4 actions: pick and place it (2), or first take an object out of the sink when
  what is there leaves no room (4). When some target needs 4, one of those is chosen with
  probability 1/2 (otherwise the draw is uniform), so that blocked sinks are common.
* **Observation / actions / reward / termination**: see :mod:`parl.envs.kitchen.base`.
"""

from __future__ import annotations

import numpy as np

from parl.actions import AbstractAction
from parl.envs.kitchen.base import KitchenEnv
from parl.envs.kitchen.planner import shortest_plan


class SinkEnv(KitchenEnv):
    """``parl/Kitchen-Sink-v0``."""

    setting = "sink"

    def _task(self, rng: np.random.Generator) -> tuple[AbstractAction, list[AbstractAction]] | None:
        w = self.world
        targets = [i for i in range(len(w.specs)) if w.region_of(i) not in ("sink", None)]
        if self.options.require:
            targets = [i for i in targets if w.specs[i].name in self.options.require]
        found = []
        for i in rng.permutation(targets):
            s = w.specs[int(i)]
            goal = AbstractAction.of("place", f"{s.colour} {s.category}", "sink")
            plan = shortest_plan(w, goal, max_depth=4)
            if plan is not None:
                found.append((goal, plan))
        if not found:
            return None
        long = [t for t in found if len(t[1]) > 2]
        if long and rng.random() < 0.5:
            return long[0]
        return found[0]
