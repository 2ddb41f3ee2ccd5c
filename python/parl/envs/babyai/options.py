"""Task options shared by the three settings, their validation, and the paper's two splits."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

from minigrid.core.constants import COLOR_NAMES

from parl.errors import InputError

SETTINGS = ("key-door", "all-objects", "two-corridors")
OBJECT_TYPES = ("key", "ball", "box")
ALL_TYPES = (*OBJECT_TYPES, "door")
PLAN_LENGTHS = (1, 3, 5, 7)  # 2 * depth + 1 for a target behind 0-3 locked doors

Combo = tuple[str, str]  # (colour, type)

#: The paper's generalisation splits: split -> part -> options.
SPLITS: dict[str, dict[str, dict[str, Any]]] = {
    "longer-steps": {"train": {"max_plan_length": 3}, "test": {"min_plan_length": 5}},
    "novel-combination": {"train": {"withhold": ("red key",)}, "test": {"require": ("red key",)}},
}


def parse_combo(text: str | Iterable[str]) -> Combo:
    """``"red key"`` (or ``("red", "key")``) -> ``("red", "key")``, with a clear error."""
    words = text.split() if isinstance(text, str) else list(text)
    colours = [w for w in words if w in COLOR_NAMES]
    types = [w for w in words if w in ALL_TYPES]
    unknown = [w for w in words if w not in COLOR_NAMES and w not in ALL_TYPES]
    if unknown or len(colours) != 1 or len(types) != 1 or len(words) != 2:
        raise InputError(
            f"a concept combination is one colour ({', '.join(COLOR_NAMES)}) and one type"
            f" ({', '.join(ALL_TYPES)}), like 'red key'; got {' '.join(words)!r}"
        )
    return colours[0], types[0]


@dataclass(frozen=True)
class TaskOptions:
    """What tasks a setting generates.

    ``min_plan_length``/``max_plan_length`` bound the number of abstract actions of the shortest
    solution (1, 3, 5 or 7); ``withhold`` lists (colour, type) combinations that never appear in a
    scene (so never in a goal or plan); ``require`` lists combinations one of which the goal must
    name.
    """

    setting: str
    min_plan_length: int = 1
    max_plan_length: int = 7
    withhold: tuple[Combo, ...] = ()
    require: tuple[Combo, ...] = ()

    @classmethod
    def create(
        cls,
        setting: str,
        min_plan_length: int | None = None,
        max_plan_length: int | None = None,
        withhold: Iterable[str | Iterable[str]] = (),
        require: Iterable[str | Iterable[str]] = (),
    ) -> TaskOptions:
        """Validate and normalise; raises :class:`InputError` for impossible options."""
        if setting not in SETTINGS:
            raise InputError(f"unknown BabyAI setting {setting!r}; known: {', '.join(SETTINGS)}")
        hi = 7 if max_plan_length is None else int(max_plan_length)
        if min_plan_length is None:
            # Two-Corridors' target lies at a corridor's end (7 actions) unless asked otherwise.
            lo = 7 if setting == "two-corridors" and hi >= 7 else 1
        else:
            lo = int(min_plan_length)
        if lo > hi:
            raise InputError(f"min_plan_length {lo} is above max_plan_length {hi}")
        if not any(lo <= n <= hi for n in PLAN_LENGTHS):
            raise InputError(
                f"no {setting} task needs between {lo} and {hi} abstract actions"
                f" (possible: {', '.join(map(str, PLAN_LENGTHS))})"
            )
        opts = cls(
            setting,
            lo,
            hi,
            tuple(dict.fromkeys(parse_combo(c) for c in withhold)),
            tuple(dict.fromkeys(parse_combo(c) for c in require)),
        )
        opts._check()
        return opts

    @property
    def depths(self) -> tuple[int, ...]:
        """Allowed numbers of locked doors in front of the target."""
        return tuple(
            d for d in range(4) if self.min_plan_length <= 2 * d + 1 <= self.max_plan_length
        )

    def allowed(self, colour: str, kind: str) -> bool:
        return (colour, kind) not in self.withhold

    def lock_colours(self) -> list[str]:
        """Colours usable for a locked door and its key."""
        return [c for c in COLOR_NAMES if self.allowed(c, "key") and self.allowed(c, "door")]

    def _check(self) -> None:
        both = set(self.withhold) & set(self.require)
        if both:
            raise InputError(f"{_fmt(both)} cannot be both withheld and required")
        goal_types = ("key",) if self.setting in ("key-door", "two-corridors") else OBJECT_TYPES
        bad = [c for c in self.require if c[1] not in goal_types]
        if bad:
            raise InputError(
                f"{self.setting} goals pick up a {' or '.join(goal_types)};"
                f" they can never involve {_fmt(bad)}"
            )
        if not any(self.allowed(c, "door") for c in COLOR_NAMES):
            raise InputError("withholding every door colour leaves no door to build rooms with")
        locks = self.lock_colours()
        if self.setting == "two-corridors":
            if len(locks) < 6:
                missing = [c for c in self.withhold if c[1] in ("key", "door")]
                raise InputError(
                    f"two-corridors needs a locked door and a key of every colour;"
                    f" it cannot do without {_fmt(missing)}"
                )
        elif len(locks) < 3:
            raise InputError(
                f"{self.setting} needs 3 colours free for locked doors and their keys;"
                f" withholding {_fmt(self.withhold)} leaves {len(locks)}"
            )
        if self.setting == "key-door" and 3 in self.depths and len(self.depths) == 1:
            spare = [c for c in COLOR_NAMES if self.allowed(c, "key")]
            if len(spare) < 4:
                raise InputError("a target behind 3 locked doors needs a 4th key colour")

    def with_changes(self, **changes: Any) -> TaskOptions:
        return replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        return {
            "setting": self.setting,
            "min_plan_length": self.min_plan_length,
            "max_plan_length": self.max_plan_length,
            "withhold": [" ".join(c) for c in self.withhold],
            "require": [" ".join(c) for c in self.require],
        }


def split_options(split: str, part: str) -> dict[str, Any]:
    """Options of one part (``train``/``test``) of a paper split (``longer-steps``, ...)."""
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    if part not in SPLITS[split]:
        raise InputError(f"split part must be one of {', '.join(SPLITS[split])}, got {part!r}")
    return dict(SPLITS[split][part])


def _fmt(combos: Iterable[Combo]) -> str:
    return ", ".join(f"'{c} {t}'" for c, t in combos) or "nothing"
