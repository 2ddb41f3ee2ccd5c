"""Behaviour-cloning samples of the BabyAI baselines of Table 1, and the instruction vocabulary.

Both baselines clone the demonstrations of a dataset, and only those: trajectories that reach the
goal and are not failure trajectories (``success and not failure``; exploration trajectories with
random actions and failure trajectories are not behaviour to clone). The condition is the
instruction itself (the mission sentence, word tokens of :data:`MISSION_WORDS`), not a parsed goal.

* :func:`end_to_end_samples`: minigrid's egocentric 7x7x3 view before every primitive action of a
  demonstration, labelled with that action (7 classes). The datasets store the full 13x13x5 grid,
  not the egocentric view, so each demonstration is replayed (its seed, its recorded primitive
  actions, in an env of the dataset's collection options); every replayed full observation is
  checked against the recorded one, so a replay that diverges is an error, never a silent
  mislabel.
* :func:`high_level_samples`: the full 13x13x5 observation before every abstract action of a
  demonstration, labelled with the action's index in :data:`parl.envs.babyai.SCHEMA` (24
  classes), executed at test time by the oracle controller.

Both have :func:`parl.policies.samples.low_level_samples`'s signature, so ``parl.policies.bc``
trains them (``kind = "end-to-end"`` or ``"high-level"``). ``limit`` counts dataset trajectories
(the first ``limit``, of which only the demonstrations are used), as for the low-level policy.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from parl.data.dataset import Dataset
from parl.errors import DatasetError, InputError
from parl.policies.samples import PRIMITIVE_ACTIONS, Samples

#: The instruction vocabulary: BabyAI's instruction language (verbs, articles, connectives,
#: locations, colours, object types), fixed so that it does not depend on a dataset. Id 0 pads.
MISSION_WORDS: tuple[str, ...] = (
    "<pad>",
    *("go", "to", "pick", "up", "open", "put", "next"),
    *("the", "a", "and", "then", "after", "you", ","),
    *("in", "front", "of", "behind", "on", "your", "left", "right"),
    *("red", "green", "blue", "purple", "yellow", "grey"),
    *("key", "ball", "box", "door", "object"),
)
MISSION_IDS = {w: i for i, w in enumerate(MISSION_WORDS)}

#: Tokens per instruction ("pick up the red key" takes 5; the rest is padding).
MISSION_TOKENS = 8

#: Side of minigrid's egocentric view (``agent_view_size``), and its channels.
VIEW_SIZE = 7
VIEW_SHAPE: tuple[int, int, int] = (VIEW_SIZE, VIEW_SIZE, 3)


def mission_words(mission: str) -> list[str]:
    """The words of an instruction: lower case, split on spaces, a comma its own word."""
    return mission.lower().replace(",", " , ").split()


def mission_tokens(mission: str, max_tokens: int = MISSION_TOKENS) -> np.ndarray:
    """``int64 [max_tokens]``: the word ids of ``mission``, padded with 0.

    A word outside :data:`MISSION_WORDS`, or more words than ``max_tokens``, is an
    :class:`InputError` that says which."""
    if not isinstance(mission, str):
        raise InputError(f"an instruction must be a string, got {type(mission).__name__}")
    words = mission_words(mission)
    unknown = [w for w in words if w not in MISSION_IDS]
    if unknown:
        shown = ", ".join(repr(w[:40]) for w in unknown[:5])
        raise InputError(
            f"instruction {mission[:200]!r} has words outside the BabyAI vocabulary: {shown}"
            f" (known: {' '.join(MISSION_WORDS[1:])})"
        )
    if len(words) > max_tokens:
        raise InputError(
            f"instruction {mission[:200]!r} has {len(words)} words; at most {max_tokens} fit"
        )
    out = np.zeros(max_tokens, np.int64)
    out[: len(words)] = [MISSION_IDS[w] for w in words]
    return out


def egocentric_view(u: Any) -> np.ndarray:
    """minigrid's egocentric view of the unwrapped env ``u``: ``uint8 [7, 7, 3]`` (type, colour,
    state of each cell in view, 0 where unseen; the carried object shows at the agent's cell),
    exactly what ``MiniGridEnv.gen_obs`` puts in ``"image"`` (our envs override ``gen_obs``)."""
    grid, visible = u.gen_obs_grid()
    return grid.encode(visible)


@dataclass(frozen=True)
class Demonstration:
    """The dataset rows of one demonstration (a successful, non-failure trajectory)."""

    index: int  # trajectory index in the dataset (the split groups samples by it)
    seed: int  # the env seed it was collected with
    instruction: str  # the mission sentence
    actions: np.ndarray  # int64 [n, K] abstract-action token rows
    states: np.ndarray  # uint8 [n + 1, 13, 13, 5] observations before/after each action
    low_observations: np.ndarray  # uint8 [m, 13, 13, 5] observation before each primitive action
    low_actions: np.ndarray  # int64 [m] primitive actions


def demonstrations(ds: Dataset, limit: int = 0) -> Iterator[Demonstration]:
    """The demonstrations among the first ``limit`` trajectories of ``ds`` (0 = all), in order,
    reading each shard's arrays once."""
    for f, keep, base in ds.prefix(limit):
        ao, lo = f["action_offset"][: keep + 1], f["low_offset"][: keep + 1]
        ok = f["success"][:keep].astype(bool) & ~f["failure"][:keep].astype(bool)
        seeds, instructions = f["seed"][:keep], f["instruction"][:keep]
        actions = f["action"][: int(ao[keep])]
        states = f["state"][: int(ao[keep]) + keep]
        low_obs = f["low_observation"][: int(lo[keep])]
        low_act = f["low_action"][: int(lo[keep])].astype(np.int64)
        for j in np.flatnonzero(ok):
            a, b, la, lb = int(ao[j]), int(ao[j + 1]), int(lo[j]), int(lo[j + 1])
            yield Demonstration(
                base + int(j),
                int(seeds[j]),
                instructions[j].decode(),
                actions[a:b],
                states[a + j : b + j + 1],
                low_obs[la:lb],
                low_act[la:lb],
            )


def replay_env(ds: Dataset) -> Any:
    """An env of the dataset's setting with its collection options (to replay its seeds)."""
    from parl.envs.babyai import make

    config = ds.config
    options = dict(config.get("options", {}))
    setting = options.pop("setting", config.get("setting"))
    if not setting:
        raise DatasetError(f"{ds.path} records no setting in its collection config")
    return make(setting, **options)


def replay_views(env: Any, demo: Demonstration) -> np.ndarray:
    """``uint8 [m, 7, 7, 3]``: the egocentric view before each primitive action of ``demo``,
    replayed in ``env``; raises :class:`DatasetError` where the replay leaves the recording."""
    u = env.unwrapped
    env.reset(seed=demo.seed)
    if u.mission != demo.instruction:
        raise DatasetError(
            f"trajectory {demo.index} (seed {demo.seed}): the env gives {u.mission!r}, the"
            f" dataset {demo.instruction!r}; replay it with the dataset's collection options"
        )
    views = np.zeros((len(demo.low_actions), *VIEW_SHAPE), np.uint8)
    for k, a in enumerate(demo.low_actions):
        if not np.array_equal(u.last_obs, demo.low_observations[k]):
            raise DatasetError(
                f"trajectory {demo.index} (seed {demo.seed}): replay diverges from the recording"
                f" at primitive step {k}"
            )
        views[k] = egocentric_view(u)
        env.step(int(a))
    return views


def _samples(
    parts: dict[str, list[np.ndarray]],
    kinds: list[str],
    num_actions: int,
    info: dict[str, Any],
    path: str | Path,
) -> Samples:
    if not parts["targets"]:
        raise DatasetError(f"{path} has no demonstrations (successful, non-failure trajectories)")
    return Samples(
        np.concatenate(parts["obs"]),
        np.concatenate(parts["tokens"]).astype(np.int64),
        np.concatenate(parts["targets"]).astype(np.int64),
        np.concatenate(parts["traj"]).astype(np.int64),
        np.concatenate(parts["kind"]).astype(np.int64),
        kinds,
        list(MISSION_WORDS),
        num_actions,
        info,
    )


def _open(path: str | Path) -> Dataset:
    ds = Dataset(path)
    if ds.domain != "babyai":
        ds.close()
        raise DatasetError(f"{path}: the BabyAI baselines need a BabyAI dataset, not {ds.domain}")
    return ds


def end_to_end_samples(path: str | Path, limit: int = 0) -> Samples:
    """End-to-End BC samples: (egocentric 7x7x3 view, instruction tokens, primitive action)."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "tokens", "targets", "traj")}
    demos = 0
    with _open(path) as ds:
        env = replay_env(ds)
        for demo in demonstrations(ds, limit):
            views = replay_views(env, demo)
            m = len(views)
            parts["obs"].append(views)
            parts["targets"].append(demo.low_actions)
            parts["tokens"].append(np.repeat(mission_tokens(demo.instruction)[None], m, 0))
            parts["traj"].append(np.full(m, demo.index, np.int64))
            demos += 1
        info = _info(ds, path, limit, demos)
    parts["kind"] = parts["targets"]  # accuracy per primitive action
    return _samples(parts, list(PRIMITIVE_ACTIONS), len(PRIMITIVE_ACTIONS), info, path)


def high_level_samples(path: str | Path, limit: int = 0) -> Samples:
    """High-Level BC samples: (full 13x13x5 observation, instruction tokens, index of the
    abstract action taken there in :data:`parl.envs.babyai.SCHEMA`)."""
    from parl.envs.babyai import SCHEMA

    verbs = sorted({a.verb for a in SCHEMA.actions})
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "tokens", "targets", "traj")}
    parts["kind"] = []
    demos = 0
    with _open(path) as ds:
        for demo in demonstrations(ds, limit):
            decoded = [ds.schema.decode(row) for row in demo.actions]
            n = len(decoded)
            if n == 0:
                continue
            parts["obs"].append(demo.states[:n])
            parts["targets"].append(np.array([SCHEMA.action_index[a] for a in decoded]))
            parts["kind"].append(np.array([verbs.index(a.verb) for a in decoded]))
            parts["tokens"].append(np.repeat(mission_tokens(demo.instruction)[None], n, 0))
            parts["traj"].append(np.full(n, demo.index, np.int64))
            demos += 1
        info = _info(ds, path, limit, demos)
    return _samples(parts, verbs, len(SCHEMA.actions), info, path)


def _info(ds: Dataset, path: str | Path, limit: int, demos: int) -> dict[str, Any]:
    read = min(len(ds), limit) if limit else len(ds)
    return {
        "dataset": str(path),
        "trajectories": read,
        "demonstrations": demos,
        "collection": ds.config,
    }
