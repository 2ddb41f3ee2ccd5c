"""Camera images of a scene composed from cached layers: the fixtures, and each object at its pose.

Without shadows, TinyRenderer shades every body on its own, so a camera's image is the per-pixel
nearest of the images of its bodies rendered one at a time. The cache keeps, per camera and image
size, one render of the fixtures (static for the scene) and one render of each object at each pose
it has taken; a state costs a render only for an object at a pose not seen before, in the cameras
whose view its bounding box reaches. Layers are rendered in a second, render-only PyBullet client
that holds visual copies of the scene's bodies (an object layer shows its object alone), so the
world's own state is never touched; their segmentation ids are mapped back to the world's body
ids. Objects win depth ties against the fixtures they rest on, as they do in a render of the
whole scene.

A trajectory changes one object at a time and every trajectory of a scene starts from the same
snapshot, so most layers are reused. The world clears the cache whenever it builds a scene.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pybullet as p

from parl.envs.kitchen.cameras import Camera, Image, in_view, render
from parl.envs.kitchen.geometry import create_body

AWAY = ((0.0, 0.0, -50.0), (0.0, 0.0, 0.0, 1.0))  # below the floor, beyond every camera's range


def _corners(client: int, body: int) -> np.ndarray:
    """The 8 homogeneous corners ``[8, 4]`` of a body's bounding box (its base: no links)."""
    lo, hi = p.getAABB(body, -1, physicsClientId=client)
    return np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])])  # fmt: skip


class RenderCache:
    """Layered renders of one scene (see the module docstring); ``hits`` and ``misses`` count
    layers reused and rendered."""

    def __init__(self) -> None:
        self.client = -1
        self.copies: list[int] = []  # render-client body of each world object
        self.fixtures: list[tuple[int, tuple]] = []  # render-client fixture bodies and poses
        self.shown = True  # whether the fixtures are in place (else away, for object layers)
        self.lookup = np.zeros(0, np.int64)  # render-client body id -> world body id
        self.layers: dict[tuple, Image] = {}
        self.clips: dict[tuple, np.ndarray] = {}
        self.stale = True
        self.hits = self.misses = 0

    def clear(self) -> None:
        """Forget the scene (its layers and copies); the next render rebuilds them."""
        self.layers.clear()
        self.clips.clear()  # a new scene has new cameras
        self.stale = True

    def close(self) -> None:
        """Disconnect the render client (the world's ``close`` calls it)."""
        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1

    def _copy_scene(self, world: Any) -> None:
        """Visual copies of the world's fixtures and objects in the render client (objects away)."""
        if self.client < 0:
            self.client = p.connect(p.DIRECT)
        c = self.client
        p.resetSimulation(physicsClientId=c)
        fixtures = world.layout.build(c, decor=world.decor)
        pairs = [(fixtures[name], body) for name, body in world.fixtures.items()]
        self.fixtures = [
            (b, p.getBasePositionAndOrientation(b, physicsClientId=c)) for b in fixtures.values()
        ]
        self.shown = True
        self.copies = [create_body(c, s.parts(), *AWAY) for s in world.specs]
        pairs += list(zip(self.copies, world.bodies, strict=True))
        self.lookup = np.full(max(r for r, _ in pairs) + 1, -1, np.int64)
        for r, w in pairs:
            self.lookup[r] = w
        self.stale = False

    def _clip(self, cam: Camera, width: int, height: int) -> np.ndarray:
        key = (cam, width, height)
        if key not in self.clips:
            self.clips[key] = cam.clip(width, height)
        return self.clips[key]

    def _layer(self, key: tuple, cam: Camera, width: int, height: int, show: int | None) -> Image:
        """The render of the fixtures (``show`` None) or of object copy ``show`` alone."""
        img = self.layers.get(key)
        if img is not None:
            self.hits += 1
            return img
        self.misses += 1
        c = self.client
        if self.shown != (show is None):
            for body, pose in self.fixtures:
                where = pose if show is None else AWAY
                p.resetBasePositionAndOrientation(body, *where, physicsClientId=c)
            self.shown = show is None
        if show is not None:
            p.resetBasePositionAndOrientation(self.copies[show], *key[-1], physicsClientId=c)
        raw = render(c, cam, width, height)
        if show is not None:
            p.resetBasePositionAndOrientation(self.copies[show], *AWAY, physicsClientId=c)
        ids = np.where(raw.seg >= 0, raw.seg & 0xFFFFFF, 0)
        seg = np.where(raw.seg >= 0, self.lookup[ids], -1)
        img = self.layers[key] = Image(raw.rgb, raw.depth, seg.astype(np.int32), raw.unproject)
        return img

    def render(self, world: Any, cams: list[Camera], width: int, height: int) -> list[Image]:
        """The images of ``cams`` for the world's current state."""
        if self.stale:
            self._copy_scene(world)
        wc = world.client
        objects = [
            (i, p.getBasePositionAndOrientation(b, physicsClientId=wc), _corners(wc, b))
            for i, b in enumerate(world.bodies)
        ]
        out = []
        for cam in cams:
            clip = self._clip(cam, width, height)
            base = self._layer((cam, width, height), cam, width, height, None)
            rgb, depth, seg = base.rgb, base.depth, base.seg
            for i, pose, corners in objects:
                if not in_view(clip, corners):
                    continue
                layer = self._layer((cam, width, height, i, pose), cam, width, height, i)
                near = (layer.seg >= 0) & (layer.depth <= depth)
                if near.any():
                    if rgb is base.rgb:
                        rgb, depth, seg = rgb.copy(), depth.copy(), seg.copy()
                    rgb[near], depth[near] = layer.rgb[near], layer.depth[near]
                    seg[near] = layer.seg[near]
            out.append(Image(rgb, depth, seg, base.unproject))
        return out
