"""Scene sampling: a layout, up to 4 distinct objects and where each starts.

:class:`SceneOptions` carries the split choices: the layout ``family``, the object ``variants``
(instances), ``withhold`` (colour/type pairs that never appear, e.g. ``"red bowl"``) and
``require`` (one of these pairs must appear: it becomes the goal's object). Objects in a scene have
distinct (colour, type) pairs, so every abstract action names at most one object.

Initial locations: **all-objects** draws each object's location uniformly over the five;
**sink** puts a random subset of the objects (each with probability 1/2) in the sink and the
others uniformly on the other four locations. An object that fits nowhere it is sent is dropped.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from parl.envs import KITCHEN_SETTINGS
from parl.envs.kitchen.layout import FAMILIES, LOCATIONS, KitchenLayout
from parl.envs.kitchen.objects import CATEGORIES, COLOUR_NAMES, VARIANTS, ObjectSpec, sample_spec
from parl.errors import InputError, UnknownWordError

SETTINGS = KITCHEN_SETTINGS


def parse_pair(text: str) -> tuple[str, str]:
    """``"red bowl"`` -> ``("red", "bowl")``, with clear errors for unknown words."""
    words = text.replace("_", " ").split()
    if len(words) == 3 and "-".join(words[1:]) in CATEGORIES:
        words = [words[0], "-".join(words[1:])]
    if len(words) != 2:
        raise InputError(f"expected '<colour> <type>', got {text!r}")
    colour, kind = words
    if colour not in COLOUR_NAMES:
        raise UnknownWordError([colour], COLOUR_NAMES, "colour")
    if kind not in CATEGORIES:
        raise UnknownWordError([kind], CATEGORIES, "object type")
    return colour, kind


@dataclass(frozen=True)
class SceneOptions:
    """How scenes are drawn (see the module docstring)."""

    setting: str = "all-objects"
    family: str = "train"
    variants: tuple[int, ...] = (0, 1)
    withhold: tuple[str, ...] = ()
    require: tuple[str, ...] = ()
    min_objects: int = 2
    max_objects: int = 4
    _pairs: tuple = field(default=(), compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.setting not in SETTINGS:
            raise InputError(f"unknown kitchen setting {self.setting!r}; known: {SETTINGS}")
        if self.family not in FAMILIES:
            raise InputError(f"unknown layout family {self.family!r}; known: {FAMILIES}")
        variants = tuple(int(v) for v in self.variants)
        if not variants or any(v not in VARIANTS for v in variants):
            raise InputError(f"variants must be a non-empty subset of {VARIANTS}, got {variants}")
        if not 1 <= self.min_objects <= self.max_objects <= 4:
            raise InputError("need 1 <= min_objects <= max_objects <= 4")
        withhold = tuple(" ".join(parse_pair(w)) for w in self.withhold)
        require = tuple(" ".join(parse_pair(w)) for w in self.require)
        if set(withhold) & set(require):
            raise InputError(f"{sorted(set(withhold) & set(require))} both withheld and required")
        object.__setattr__(self, "variants", variants)
        object.__setattr__(self, "withhold", withhold)
        object.__setattr__(self, "require", require)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data.pop("_pairs")
        data["variants"] = list(self.variants)
        data["withhold"] = list(self.withhold)
        data["require"] = list(self.require)
        return data


@dataclass(frozen=True)
class Scene:
    """A sampled scene before building: layout, objects, start locations."""

    layout: KitchenLayout
    specs: list[ObjectSpec]
    locations: list[str]


def sample_scene(rng: np.random.Generator, options: SceneOptions) -> Scene:
    """Draw a scene (see the module docstring)."""
    layout = KitchenLayout.sample(rng, options.family)
    n = int(rng.integers(options.min_objects, options.max_objects + 1))
    banned = {parse_pair(w) for w in options.withhold}
    pairs: list[tuple[str, str]] = []
    if options.require:
        pairs.append(parse_pair(options.require[int(rng.integers(0, len(options.require)))]))
    while len(pairs) < n:
        pair = (str(rng.choice(COLOUR_NAMES)), str(rng.choice(CATEGORIES)))
        if pair not in banned and pair not in pairs:
            pairs.append(pair)
    order = rng.permutation(len(pairs))
    pairs = [pairs[i] for i in order]
    specs = [sample_spec(rng, kind, colour, options.variants) for colour, kind in pairs]
    if options.setting == "sink":
        others = [loc for loc in LOCATIONS if loc != "sink"]
        locations = [
            "sink" if rng.random() < 0.5 else others[int(rng.integers(0, len(others)))]
            for _ in specs
        ]
    else:
        locations = [LOCATIONS[int(rng.integers(0, len(LOCATIONS)))] for _ in specs]
    return Scene(layout, specs, locations)


def split_options(name: str, part: str) -> dict[str, Any]:
    """:class:`SceneOptions` keywords of a paper split: ``new-environment`` or
    ``novel-combination``, part ``train`` or ``test``; ``paper/train`` is the training side of
    both at once (training layouts and instances, no red bowl), so one training set per setting
    serves both test splits."""
    table = {
        ("paper", "train"): {"family": "train", "variants": (0, 1), "withhold": ("red bowl",)},
        ("new-environment", "train"): {"family": "train", "variants": (0, 1)},
        ("new-environment", "test"): {"family": "heldout", "variants": (2,)},
        ("novel-combination", "train"): {"withhold": ("red bowl",)},
        ("novel-combination", "test"): {"require": ("red bowl",)},
    }
    if (name, part) not in table:
        known = sorted({f"{n}/{p}" for n, p in table})
        raise InputError(f"unknown kitchen split {name}/{part}; known: {', '.join(known)}")
    return dict(table[(name, part)])
