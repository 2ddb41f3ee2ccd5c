"""The one observation layout of the BabyAI settings (see the package docstring).

``observe(env)`` returns a ``uint8`` array of :data:`OBS_SHAPE` = ``(13, 13, 5)`` indexed
``[x, y, channel]`` (minigrid's column-major order, as ``FullyObsWrapper``):

* channel 0: object type index (``OBJECT_TO_IDX``: 1 empty, 2 wall, 4 door, 5 key, 6 ball, 7 box,
  10 agent),
* channel 1: colour index (``COLOR_TO_IDX``: red 0, green 1, blue 2, purple 3, yellow 4, grey 5;
  walls are grey, empty cells 0),
* channel 2: state (doors: 0 open, 1 closed, 2 locked; the agent cell: its direction 0-3),
* channels 3 and 4: the carried object's type and colour index, the same value in every cell
  (both 0 when nothing is carried).

The agent's cell holds ``(10, 0, direction)``, which hides an open door the agent stands in. The
environments return it as ``float32`` (the same values), the datasets store it as ``uint8``.
"""

from __future__ import annotations

import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

GRID_SIZE = 13
OBS_SHAPE: tuple[int, int, int] = (GRID_SIZE, GRID_SIZE, 5)
AGENT_IDX = OBJECT_TO_IDX["agent"]
EMPTY_IDX = OBJECT_TO_IDX["empty"]


def cell_values() -> np.ndarray:
    """Every ``(type, colour, state, carried type, carried colour)`` a cell of these settings can
    hold, ``uint8 [N, 5]``: empty, wall (grey), doors of each colour in each state, keys, balls and
    boxes of each colour, the agent facing each way, each with nothing or any key, ball or box
    carried. Combinations a split withholds are included: the list is of what the layout can
    express, not of what a dataset shows."""
    colours = range(len(COLOR_TO_IDX))
    objects = [OBJECT_TO_IDX[t] for t in ("key", "ball", "box")]
    cells = [(EMPTY_IDX, 0, 0), (OBJECT_TO_IDX["wall"], COLOR_TO_IDX["grey"], 0)]
    cells += [(OBJECT_TO_IDX["door"], c, s) for c in colours for s in range(3)]
    cells += [(t, c, 0) for t in objects for c in colours]
    cells += [(AGENT_IDX, 0, d) for d in range(4)]
    carried = [(0, 0)] + [(t, c) for t in objects for c in colours]
    return np.array([(*cell, *held) for cell in cells for held in carried], dtype=np.uint8)


def static_base(env) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """The wall/empty encoding of a freshly generated grid and the non-wall cells to rescan.

    Walls never change after generation, so each step only re-encodes the other cells.
    """
    w, h = env.width, env.height
    base = np.zeros((w, h, 5), dtype=np.uint8)
    base[:, :, 0] = EMPTY_IDX
    dynamic = []
    for k, obj in enumerate(env.grid.grid):
        x, y = k % w, k // w
        if obj is not None and obj.type == "wall":
            base[x, y, :3] = obj.encode()
        else:
            dynamic.append((k, x, y))
    return base, dynamic


def observe(env) -> np.ndarray:
    """Encode the full state of a (unwrapped) PARL BabyAI env as ``uint8`` :data:`OBS_SHAPE`."""
    if getattr(env, "_obs_grid", None) is not env.grid:
        env._obs_base, env._obs_dynamic = static_base(env)
        env._obs_grid = env.grid
    out = env._obs_base.copy()
    cells = env.grid.grid
    for k, x, y in env._obs_dynamic:
        obj = cells[k]
        if obj is not None:
            out[x, y, :3] = obj.encode()
    ax, ay = int(env.agent_pos[0]), int(env.agent_pos[1])
    out[ax, ay, :3] = (AGENT_IDX, 0, env.agent_dir)
    if env.carrying is not None:
        t, c, _ = env.carrying.encode()
        out[:, :, 3] = t
        out[:, :, 4] = c
    return out
