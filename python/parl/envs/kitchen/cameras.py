"""Six fixed RGB-D cameras with instance segmentation, and exact back-projection to points.

:func:`default_cameras` places three front views (left, centre, right), a top-down view over
the sink, a view into the cabinet and one at the shelf, all computed from the layout. Rendering
uses PyBullet's TinyRenderer (CPU, no system libraries, deterministic). Its pixel convention is
not the pixel centre: the ray of pixel (row, col) passes through NDC ``x = 2 col / W - 1``,
``y = 1 - 2 (row + 1) / H`` (measured: flat surfaces come back exact to about 1e-6 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from parl.envs.kitchen.layout import KitchenLayout

NEAR, FAR = 0.1, 4.0


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: eye and target (world), vertical field of view (degrees)."""

    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    fov: float = 60.0

    def matrices(self, width: int, height: int) -> tuple[list[float], list[float]]:
        view = p.computeViewMatrix(self.eye, self.target, (0, 0, 1))
        proj = p.computeProjectionMatrixFOV(self.fov, width / height, NEAR, FAR)
        return view, proj

    def clip(self, width: int, height: int) -> np.ndarray:
        """The 4x4 clip matrix (projection times view) of world points."""
        return clip_matrix(*self.matrices(width, height))


def clip_matrix(view: list[float], proj: list[float]) -> np.ndarray:
    """Projection times view, from PyBullet's column-major matrices."""
    v = np.asarray(view, np.float64).reshape(4, 4).T
    return np.asarray(proj, np.float64).reshape(4, 4).T @ v


@dataclass(frozen=True)
class Image:
    """One camera's render: rgb uint8 [H, W, 3], NDC depth float32 [H, W], body ids int32."""

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    unproject: np.ndarray  # 4x4 NDC -> world


def default_cameras(layout: KitchenLayout) -> list[Camera]:
    """The six views of a kitchen."""
    r = layout.regions()
    h, d = layout.height, layout.depth
    xl, xr = layout.x_left, layout.x_right
    sx = sum(layout.x_sink) / 2
    front_y, front_z = -d - 0.8, h + 0.65
    cams = [
        Camera(name, (x, front_y, front_z), (x * 0.8, -d / 2, h + 0.12), 60.0)
        for name, x in (("front-left", xl[0] + 0.25), ("front", sx), ("front-right", xr[1] - 0.25))
    ]
    s = r["sink"]
    cams.append(
        Camera("sink", (sx, s.ymin - 0.3, h + 0.75), (sx, (s.ymin + s.ymax) / 2, s.z), 50.0)
    )
    c = r["cabinet"]
    assert c.zmax is not None
    cxc = (c.xmin + c.xmax) / 2
    mid = (c.z + c.zmax) / 2
    cams.append(Camera("cabinet", (cxc, -d - 0.35, mid + 0.08), (cxc, -0.1, c.z + 0.04), 55.0))
    t = r["top-shelf"]
    txc = (t.xmin + t.xmax) / 2
    cams.append(Camera("top-shelf", (txc, -d - 0.3, t.z + 0.45), (txc, -0.1, t.z + 0.02), 55.0))
    return cams


def in_view(clip: np.ndarray, corners: np.ndarray) -> bool:
    """Whether a box (its corners ``[8, 4]``) may show in the view of the clip matrix ``clip``
    (projection times view): false only when all corners lie beyond one clip plane."""
    c = corners @ clip.T  # [8, 4] clip coordinates
    w = c[:, 3:]
    outside = np.concatenate([c[:, :3] > w, c[:, :3] < -w], axis=1)  # [8, 6] per plane
    return not outside.all(axis=0).any()


def render(client: int, cam: Camera, width: int, height: int) -> Image:
    """Render one camera (TinyRenderer, no shadows)."""
    view, proj = cam.matrices(width, height)
    _, _, rgb, depth, seg = p.getCameraImage(
        width,
        height,
        view,
        proj,
        renderer=p.ER_TINY_RENDERER,
        shadow=0,
        physicsClientId=client,
    )
    rgb = np.asarray(rgb, np.uint8).reshape(height, width, 4)[..., :3]
    depth = np.asarray(depth, np.float32).reshape(height, width)
    seg = np.asarray(seg, np.int32).reshape(height, width)
    return Image(rgb, depth, seg, np.linalg.inv(clip_matrix(view, proj)))


def backproject(img: Image, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """World xyz (float64 [n, 3]) of the given pixels."""
    h, w = img.depth.shape
    ndc = np.stack(
        [
            2.0 * cols / w - 1.0,
            1.0 - 2.0 * (rows + 1.0) / h,
            2.0 * img.depth[rows, cols].astype(np.float64) - 1.0,
            np.ones(len(rows)),
        ],
        axis=1,
    )
    world = ndc @ img.unproject.T
    return world[:, :3] / world[:, 3:]


def body_ids(seg: np.ndarray) -> np.ndarray:
    """Body id per pixel, -1 for background (PyBullet packs the link index in bits 24+)."""
    return np.where(seg >= 0, seg & 0xFFFFFF, -1)
