"""The action schemas of the paper's two domains, as the instruction language names them.

These are the lead's fixed conventions (BabyAI: 24 actions, Kitchen: 360), written down once so
that templates, corpora and tests agree; discovery must recover them from instructions alone.
"""

from __future__ import annotations

from parl.actions import ActionSchema

BABYAI_COLORS = ("red", "green", "blue", "purple", "yellow", "grey")
BABYAI_TYPES = ("key", "ball", "box", "door")
KITCHEN_COLORS = ("red", "green", "blue", "yellow", "grey", "brown")
KITCHEN_TYPES = ("bowl", "mug", "pan", "medicine-bottle", "water-bottle", "food")
KITCHEN_LOCATIONS = ("left-counter", "right-counter", "top-shelf", "sink", "cabinet")


def babyai_schema() -> ActionSchema:
    """(pick-up {color, type in key/ball/box}) and (open {color, door}): 24 actions."""
    return ActionSchema.build(
        categories={"color": BABYAI_COLORS, "type": BABYAI_TYPES},
        verbs={
            "pick-up": [["color", ("type", ("key", "ball", "box"))]],
            "open": [["color", ("type", ("door",))]],
        },
    )


def kitchen_schema() -> ActionSchema:
    """(pick {color, type} {location}) and (place {color, type} {location}): 360 actions."""
    return ActionSchema.build(
        categories={
            "color": KITCHEN_COLORS,
            "type": KITCHEN_TYPES,
            "location": KITCHEN_LOCATIONS,
        },
        verbs={
            "pick": [["color", "type"], ["location"]],
            "place": [["color", "type"], ["location"]],
        },
    )
