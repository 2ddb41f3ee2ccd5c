"""All-Objects: place the <colour> <type> on/in a location.

* **Mission**: "place the red bowl in the sink"; the goal ``(place red bowl sink)``.
* **Scene**: a procedural kitchen with 2-4 objects, each starting at a uniformly drawn location
  (:mod:`parl.envs.kitchen.scene`).
* **Task**: a target object (one of ``require`` if given) and a location other than its own,
  drawn until the optimal plan is exactly one pick and one place (the paper's setting).
* **Observation / actions / reward / termination**: see :mod:`parl.envs.kitchen.base`.
"""

from __future__ import annotations

import numpy as np

from parl.actions import AbstractAction
from parl.envs.kitchen.base import KitchenEnv
from parl.envs.kitchen.layout import LOCATIONS
from parl.envs.kitchen.planner import shortest_plan


class AllObjectsEnv(KitchenEnv):
    """``parl/Kitchen-AllObjects-v0``."""

    setting = "all-objects"

    def _task(self, rng: np.random.Generator) -> tuple[AbstractAction, list[AbstractAction]] | None:
        w = self.world
        targets = list(range(len(w.specs)))
        if self.options.require:
            targets = [i for i in targets if w.specs[i].name in self.options.require]
        for i in rng.permutation(targets):
            s = w.specs[int(i)]
            here = w.region_of(int(i))
            for loc in rng.permutation([x for x in LOCATIONS if x != here]):
                goal = AbstractAction.of("place", f"{s.colour} {s.category}", str(loc))
                plan = shortest_plan(w, goal, max_depth=2)
                if plan is not None:
                    return goal, plan
        return None
