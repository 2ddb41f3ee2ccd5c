"""Episode recordings: a wrapper that renders a frame after every low-level step, captioned.

:class:`FrameRecorder` wraps a PARL BabyAI env made with ``render_mode="rgb_array"``; the caption
(the abstract action being executed, its feasibility) is drawn in a banner above each frame.
:func:`write_gif` saves the frames with imageio.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

BANNER = 44


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType sizes
        return ImageFont.load_default()


def captioned(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """``frame`` (H x W x 3 uint8) with a white banner of up to two text lines on top."""
    from PIL import Image, ImageDraw

    h, w = frame.shape[:2]
    canvas = Image.new("RGB", (w, h + BANNER), "white")
    canvas.paste(Image.fromarray(frame), (0, BANNER))
    draw = ImageDraw.Draw(canvas)
    font = _font(13)
    for i, line in enumerate(lines[:2]):
        draw.text((6, 4 + 19 * i), line, fill=(20, 20, 20), font=font)
    return np.asarray(canvas)


class FrameRecorder(gym.Wrapper):
    """Records a captioned frame after ``reset`` and after every ``step``."""

    def __init__(self, env: gym.Env, tile_size: int = 24) -> None:
        super().__init__(env)
        self.tile_size = tile_size
        self.frames: list[np.ndarray] = []
        self.caption: list[str] = []

    def snapshot(self) -> None:
        frame = self.env.unwrapped.get_frame(highlight=False, tile_size=self.tile_size)
        self.frames.append(captioned(frame, self.caption))

    def reset(self, **kwargs: Any):
        out = self.env.reset(**kwargs)
        self.frames = []
        self.snapshot()
        return out

    def step(self, action: Any):
        out = self.env.step(action)
        self.snapshot()
        return out


def write_gif(frames: list[np.ndarray], path: str | Path, fps: float = 8.0, hold: int = 8) -> Path:
    """Write ``frames`` as a looping GIF, holding the last frame ``hold`` extra times."""
    import imageio.v2 as imageio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = list(frames) + [frames[-1]] * hold
    imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    return path
