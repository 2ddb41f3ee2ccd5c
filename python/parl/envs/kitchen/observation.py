"""The kitchen observation: per-object point clouds from six segmented RGB-D cameras.

**Layout** (every env, dataset and model uses it): ``points`` float32 :data:`OBS_SHAPE` =
``(11, 512, 6)`` indexed ``[slot, point, channel]`` and ``object_mask`` bool ``[11]``.

* slots 0-4: the locations in schema order — left-counter, right-counter, top-shelf, sink,
  cabinet (each location's body: a counter box, the shelf plank, the sink basin, the cabinet);
* slots 5-10: the scene's objects in scene order (at most 4 are used; 6 slots leave room);
* channels 0-2: x, y, z in metres, world frame (:mod:`parl.envs.kitchen.layout`); 3-5: r, g, b
  in [0, 1];
* ``object_mask[k]`` is True when slot k holds a body that at least one camera sees; other slots
  are all zeros. A cloud of fewer visible pixels than 512 repeats points (drawn at random).

Points are the union over the six cameras of the pixels whose segmentation id is the slot's
body, back-projected exactly, then 512 drawn uniformly at random (``sampling="random"``) or by
farthest-point sampling (``"fps"``) with the state's rng. Datasets store ``points`` as float16
(quantisation below 0.5 mm inside the kitchen's 2 m range).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parl.envs.kitchen.cameras import Image, backproject, body_ids, default_cameras, render
from parl.envs.kitchen.layout import LOCATIONS
from parl.errors import InputError

NUM_LOCATIONS = len(LOCATIONS)
MAX_OBJECTS = 6
NUM_SLOTS = NUM_LOCATIONS + MAX_OBJECTS
NUM_POINTS = 512
OBS_SHAPE = (NUM_SLOTS, NUM_POINTS, 6)
SAMPLINGS = ("random", "fps")
FPS_CANDIDATES = 4 * NUM_POINTS


@dataclass(frozen=True)
class CameraConfig:
    """Image size of each of the six cameras and how 512 points are drawn per slot."""

    width: int = 320
    height: int = 240
    sampling: str = "random"

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise InputError(f"camera images must be at least 8x8, got {self.width}x{self.height}")
        if self.sampling not in SAMPLINGS:
            raise InputError(f"sampling must be one of {SAMPLINGS}, got {self.sampling!r}")


@dataclass
class Observation:
    """``points`` [11, 512, 6] float32, ``object_mask`` [11] bool, visible pixels per slot."""

    points: np.ndarray
    object_mask: np.ndarray
    pixels: np.ndarray
    images: list[Image] | None = None


def slot_bodies(world) -> list[int]:
    """Body id of each slot (-1 when empty)."""
    if len(world.bodies) > MAX_OBJECTS:
        raise InputError(f"at most {MAX_OBJECTS} objects fit the observation")
    slots = [world.fixtures[name] for name in LOCATIONS] + list(world.bodies)
    return slots + [-1] * (NUM_SLOTS - len(slots))


def fps(xyz: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``k`` farthest points of ``xyz`` (first one at random)."""
    n = len(xyz)
    idx = np.empty(k, np.int64)
    idx[0] = int(rng.integers(0, n))
    dist = np.full(n, np.inf)
    x, y, z = (xyz[:, j].astype(np.float32) for j in range(3))
    for i in range(1, k):
        last = idx[i - 1]
        d = (x - x[last]) ** 2 + (y - y[last]) ** 2 + (z - z[last]) ** 2
        np.minimum(dist, d, out=dist)
        idx[i] = int(np.argmax(dist))
    return idx


def _sample(n: int, rng: np.random.Generator, sampling: str) -> np.ndarray:
    """Indices into ``n`` pixels: 512 (repeating when n < 512), or 2048 candidates for FPS."""
    if n < NUM_POINTS:
        return np.concatenate([np.arange(n), rng.integers(0, n, NUM_POINTS - n)])
    want = NUM_POINTS if sampling == "random" else min(n, FPS_CANDIDATES)
    return rng.choice(n, want, replace=False)


def observe(
    world, config: CameraConfig, rng: np.random.Generator, keep_images: bool = False
) -> Observation:
    """Render the six cameras and convert them to the slot point clouds."""
    assert world.layout is not None
    slots = slot_bodies(world)
    lookup = np.full(max(slots) + 2, -1, np.int64)  # body id -> slot (last entry: none)
    for k, body in enumerate(slots):
        if body >= 0:
            lookup[body] = k
    cams = default_cameras(world.layout)
    cache = getattr(world, "render_cache", None)
    if cache is not None:
        images = cache.render(world, cams, config.width, config.height)
    else:
        images = [render(world.client, cam, config.width, config.height) for cam in cams]
    # pixel indices of each slot, camera by camera; only the sampled pixels are back-projected
    found: list[list[tuple[int, np.ndarray]]] = [[] for _ in slots]
    for c, img in enumerate(images):
        ids = body_ids(img.seg).ravel()
        ids = np.where((ids >= 0) & (ids < len(lookup) - 1), ids, len(lookup) - 1)
        slot = lookup[ids]
        for k in np.unique(slot[slot >= 0]):
            found[k].append((c, np.flatnonzero(slot == k)))
    points = np.zeros(OBS_SHAPE, np.float32)
    mask = np.zeros(NUM_SLOTS, bool)
    pixels = np.zeros(NUM_SLOTS, np.int64)
    for k in range(NUM_SLOTS):
        if not found[k]:
            continue
        per_cam = found[k]
        counts = np.array([len(idx) for _, idx in per_cam])
        n = int(counts.sum())
        pixels[k] = n
        starts = np.concatenate([[0], np.cumsum(counts)])
        pick = _sample(n, rng, config.sampling)
        xyz = np.empty((len(pick), 3))
        rgb = np.empty((len(pick), 3), np.float32)
        for j, (c, idx) in enumerate(per_cam):
            sel = (pick >= starts[j]) & (pick < starts[j + 1])
            if not sel.any():
                continue
            flat = idx[pick[sel] - starts[j]]
            img = images[c]
            rows, cols = np.divmod(flat, config.width)
            xyz[sel] = backproject(img, rows, cols)
            rgb[sel] = img.rgb[rows, cols].astype(np.float32) / 255.0
        if config.sampling == "fps" and len(pick) > NUM_POINTS:
            keep = fps(xyz, NUM_POINTS, rng)
            xyz, rgb = xyz[keep], rgb[keep]
        points[k, :, :3] = xyz
        points[k, :, 3:] = rgb
        mask[k] = True
    return Observation(points, mask, pixels, images if keep_images else None)
