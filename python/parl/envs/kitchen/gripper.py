"""The floating gripper: a static body with two fingers at a fixed 10 cm opening.

Gripper frame: the origin lies between the fingertips, +z is the approach direction, the fingers
lie along +-x and reach 6 cm back from the tips; palm and wrist lie behind them (16 cm in all).
The gripper has collision shapes only (it is never rendered, so it occludes nothing).
"""

from __future__ import annotations

from parl.envs.kitchen.geometry import COLOURS, box, create_body, cylinder

OPENING = 0.10
FINGER = 0.06
PREGRASP = 0.03  # the pre-grasp pose is this far back along the approach axis
PARK = (0.0, -3.0, 0.5)  # where the idle gripper waits, far from everything


def gripper_parts():
    g = COLOURS["grey"]
    x = OPENING / 2 + 0.005
    return [
        box((x, 0, -FINGER / 2), (0.005, 0.01, FINGER / 2), g),
        box((-x, 0, -FINGER / 2), (0.005, 0.01, FINGER / 2), g),
        box((0, 0, -FINGER - 0.01), (x + 0.005, 0.015, 0.01), g),
        cylinder((0, 0, -FINGER - 0.06), 0.015, 0.08, g),
    ]


def create_gripper(client: int) -> int:
    """The gripper body, parked at :data:`PARK`."""
    return create_body(client, gripper_parts(), PARK, visual=False)
