"""Dataset files: a directory of HDF5 shards plus ``meta.json``; the reader yields training samples.

Layout of a dataset directory::

    meta.json            format, schema_version, the collection config, number of shards
    shard-00000.h5       trajectories [0, shard_size), written to a temporary file then renamed
    shard-00001.h5       ...

Each shard (chunked, gzip-compressed) holds N trajectories, A abstract actions, L low-level steps:

* ``index``, ``seed`` int64 [N]; ``instruction`` str [N]; ``goal`` int64 [N, K] (token ids);
  ``plan_length`` int16 [N] (shortest plan from the initial state); ``success``/``failure``
  bool [N];
  ``action_offset`` int64 [N + 1]: trajectory i's actions are rows ``action_offset[i]:[i + 1]``;
* ``action`` int64 [A, K] token ids (:data:`parl.envs.babyai.SCHEMA`); ``feasible`` bool [A];
* ``state`` uint8 [A + N, *obs_shape] and ``segment`` int64 [A + N]: trajectory i owns rows
  ``action_offset[i] + i`` onwards (n_i + 1 of them): its states and its low-level segment bounds;
* ``low_observation`` uint8 [L, *obs_shape], ``low_action`` int8 [L]; ``segment`` bounds are
  relative to the trajectory's ``low_offset`` int64 [N + 1].

The shard's attributes repeat ``format`` and ``schema_version`` so each file is self-describing.

**Domains.** A shard's ``domain`` attribute (and ``meta.json``'s ``domain``) says which schema its
token ids use: ``"babyai"`` (the default, also for shards written before the attribute existed)
or ``"kitchen"`` (:func:`parl.language.domains.kitchen_schema`). Kitchen shards store
``state`` float16 [A + N, 11, 512, 6] (slot point clouds, :mod:`parl.envs.kitchen.observation`)
plus ``object_mask`` bool [A + N, 11] and ``labels`` bool [A + N, 360] (the simulated
feasibility of every schema action in that state) on the same rows, and no low level
(``low_observation`` and ``low_action`` empty, ``segment`` zeros); they read back as
:class:`~parl.data.kitchen_records.KitchenTrajectory`. The layout of BabyAI shards is unchanged,
so the schema version stays 1.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from parl.actions import ActionSchema
from parl.data.records import Trajectory
from parl.errors import DatasetError

FORMAT = "parl-dataset"
SCHEMA_VERSION = 1
META = "meta.json"


def shard_name(i: int) -> str:
    return f"shard-{i:05d}.h5"


DOMAINS = ("babyai", "kitchen")


#: The stored state shape of each domain: ``parl.envs.babyai.OBS_SHAPE`` and
#: ``parl.envs.kitchen.OBS_SHAPE`` (a test checks they agree), here so that reading a dataset
#: needs neither env's dependencies.
STATE_SHAPES = {"babyai": (13, 13, 5), "kitchen": (11, 512, 6)}


def _schema(domain: str = "babyai") -> ActionSchema:
    if domain == "babyai":
        from parl.envs.babyai import SCHEMA

        return SCHEMA
    if domain == "kitchen":
        from parl.language.domains import kitchen_schema

        return kitchen_schema()
    raise DatasetError(f"unknown dataset domain {domain!r}; this parl reads {', '.join(DOMAINS)}")


def _domain_of(trajectories: Sequence[Trajectory], attrs: dict[str, Any] | None) -> str:
    masks = {hasattr(t, "object_mask") for t in trajectories}
    if len(masks) > 1:
        raise DatasetError("a shard cannot mix kitchen and BabyAI trajectories")
    if masks == {True}:
        return "kitchen"
    return str((attrs or {}).get("domain", "babyai"))


def write_shard(
    path: str | Path, trajectories: Sequence[Trajectory], attrs: dict[str, Any] | None = None
) -> Path:
    """Write trajectories to ``path`` atomically (a temporary file renamed into place)."""
    path = Path(path)
    domain = _domain_of(trajectories, attrs)
    schema = _schema(domain)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    n = len(trajectories)
    action_offset = np.zeros(n + 1, np.int64)
    low_offset = np.zeros(n + 1, np.int64)
    for i, t in enumerate(trajectories):
        action_offset[i + 1] = action_offset[i] + len(t.actions)
        low_offset[i + 1] = low_offset[i] + t.num_steps
    obs_shape = trajectories[0].states.shape[1:] if n else (0,)

    def cat(arrays: list[np.ndarray], shape: tuple, dtype) -> np.ndarray:
        return np.concatenate(arrays) if arrays else np.zeros((0, *shape), dtype)

    with h5py.File(tmp, "w") as f:
        f.attrs.update(
            {"format": FORMAT, "schema_version": SCHEMA_VERSION, "count": n, "complete": False}
        )
        f.attrs["domain"] = domain
        for k, v in (attrs or {}).items():
            f.attrs[k] = json.dumps(v) if isinstance(v, dict | list) else v

        def put(name: str, data: np.ndarray, rows: int = 1024) -> None:
            chunks = (max(1, min(rows, len(data))), *data.shape[1:]) if len(data) else None
            f.create_dataset(name, data=data, chunks=chunks, compression="gzip" if chunks else None)

        put("index", np.asarray([t.index for t in trajectories], np.int64))
        put("seed", np.asarray([t.seed for t in trajectories], np.int64))
        f.create_dataset(
            "instruction", data=[t.instruction for t in trajectories], dtype=h5py.string_dtype()
        )
        put(
            "goal",
            np.asarray([schema.tokens(t.goal) for t in trajectories], np.int64).reshape(n, -1),
        )
        put("plan_length", np.asarray([t.plan_length for t in trajectories], np.int16))
        put("success", np.asarray([t.success for t in trajectories], bool))
        put("failure", np.asarray([t.failure for t in trajectories], bool))
        put("action_offset", action_offset)
        put("low_offset", low_offset)
        tokens = [schema.tokens(a) for t in trajectories for a in t.actions]
        put("action", np.asarray(tokens, np.int64).reshape(len(tokens), schema.max_tokens))
        put("feasible", np.asarray([x for t in trajectories for x in t.feasible], bool))
        put("state", cat([t.states for t in trajectories], obs_shape, np.uint8), rows=64)
        put("segment", cat([t.segments for t in trajectories], (), np.int64))
        if domain == "kitchen":
            masks = [t.object_mask for t in trajectories]  # type: ignore[attr-defined]
            put("object_mask", cat(masks, obs_shape[:1], bool), rows=1024)
            labels = [t.labels for t in trajectories]  # type: ignore[attr-defined]
            put("labels", cat(labels, (len(schema.actions),), bool), rows=1024)
        put(
            "low_observation",
            cat([t.low_observations for t in trajectories], obs_shape, np.uint8),
            rows=256,
        )
        put("low_action", cat([t.low_actions for t in trajectories], (), np.int8))
        f.attrs["complete"] = True
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def check_file(f: h5py.File, path: Path) -> None:
    """Raise :class:`DatasetError` unless ``f`` is a complete shard of this schema version."""
    fmt = f.attrs.get("format")
    if fmt != FORMAT:
        raise DatasetError(f"{path} is not a parl dataset shard (format {fmt!r})")
    version = int(f.attrs.get("schema_version", -1))
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"{path} has dataset schema version {version}, this parl reads version"
            f" {SCHEMA_VERSION}; collect the dataset again"
        )
    if not f.attrs.get("complete", False):
        raise DatasetError(f"{path} is an incomplete shard")


def open_shard(path: Path) -> h5py.File:
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        msg = f"{path} is not a readable HDF5 file (truncated or foreign): {exc}"
        raise DatasetError(msg) from exc
    try:
        check_file(f, path)
    except DatasetError:
        f.close()
        raise
    return f


def read_meta(directory: Path) -> dict[str, Any]:
    try:
        meta = json.loads((directory / META).read_text())
    except FileNotFoundError as exc:
        raise DatasetError(f"{directory} has no {META}: not a parl dataset directory") from exc
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{directory / META} is not valid JSON: {exc}") from exc
    if meta.get("format") != FORMAT:
        raise DatasetError(f"{directory} is not a parl dataset (format {meta.get('format')!r})")
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(
            f"{directory} has dataset schema version {meta.get('schema_version')}, this parl"
            f" reads version {SCHEMA_VERSION}; collect the dataset again"
        )
    return meta


@dataclass
class Sample:
    """A training sample: the goal, the states after each abstract action, actions, labels.

    ``states`` float32 [n + 1, *obs_shape] (``states[0]`` before the first action), ``actions``
    int64 [n, K] token ids, ``feasible`` bool [n]; kitchen samples add ``object_mask`` bool
    [n + 1, 11] (None for BabyAI).
    """

    instruction: str
    goal: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    feasible: np.ndarray
    object_mask: np.ndarray | None = None


class Dataset:
    """Read a dataset directory (or one shard file).

    ``len(ds)`` trajectories; ``ds[i]`` a :class:`Trajectory`; ``ds.samples()`` yields
    :class:`Sample` in index order. A dataset with missing shards raises :class:`DatasetError`
    unless ``partial=True``.
    """

    def __init__(self, path: str | Path, partial: bool = False) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            self.meta = read_meta(self.path)
            names = [shard_name(i) for i in range(int(self.meta["num_shards"]))]
            present = [n for n in names if (self.path / n).exists()]
            if len(present) < len(names) and not partial:
                raise DatasetError(
                    f"{self.path} is incomplete: {len(present)} of {len(names)} shards"
                    " (resume the collection, or open with partial=True)"
                )
            files = [self.path / n for n in present]
        elif self.path.exists():
            self.meta = {}
            files = [self.path]
        else:
            raise DatasetError(f"{self.path} does not exist")
        self._files = [open_shard(p) for p in files]
        counts = [int(f.attrs["count"]) for f in self._files]
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._offsets = [(f["action_offset"][:], f["low_offset"][:]) for f in self._files]
        domains = {str(f.attrs.get("domain", "babyai")) for f in self._files}
        if "domain" in self.meta:
            domains.add(str(self.meta["domain"]))
        if len(domains) > 1:
            raise DatasetError(f"{self.path} mixes dataset domains {sorted(domains)}")
        self.domain: str = domains.pop() if domains else "babyai"
        self.schema: ActionSchema = _schema(self.domain)
        want = STATE_SHAPES.get(self.domain)
        for path, f in zip(files, self._files, strict=True):
            shape = tuple(f["state"].shape[1:])
            if want is not None and shape != want:
                self.close()
                raise DatasetError(
                    f"{path} stores {self.domain} states of shape {list(shape)}; this parl's"
                    f" {self.domain} states are {list(want)}"
                )

    @property
    def config(self) -> dict[str, Any]:
        """The collection config (from ``meta.json``, or the shard's ``config`` attribute)."""
        if "config" in self.meta:
            return self.meta["config"]
        raw = self._files[0].attrs.get("config") if self._files else None
        return json.loads(raw) if raw else {}

    def close(self) -> None:
        for f in self._files:
            f.close()

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __len__(self) -> int:
        return int(self._starts[-1])

    def _locate(self, i: int) -> tuple[h5py.File, int, np.ndarray, np.ndarray]:
        if not 0 <= i < len(self):
            raise IndexError(i)
        s = int(np.searchsorted(self._starts, i, side="right") - 1)
        ao, lo = self._offsets[s]
        return self._files[s], i - int(self._starts[s]), ao, lo

    def prefix(self, limit: int = 0) -> Iterator[tuple[h5py.File, int, int]]:
        """``(shard, n, first)`` over the first ``limit`` trajectories (0 = all), for readers
        that slice whole arrays: the open shard file, how many of its trajectories to read, and
        the dataset index of its first."""
        first = 0
        for f in self._files:
            count = int(f.attrs["count"])
            n = count if not limit else max(0, min(count, limit - first))
            if n == 0:
                return
            yield f, n, first
            first += n

    def column(self, name: str) -> np.ndarray:
        """One per-trajectory or per-action column over all shards (``plan_length``, ...)."""
        return np.concatenate([f[name][:] for f in self._files]) if self._files else np.zeros(0)

    def __getitem__(self, i: int) -> Trajectory:
        f, j, ao, lo = self._locate(i)
        a, b = int(ao[j]), int(ao[j + 1])
        sa, sb = a + j, b + j + 1
        la, lb = int(lo[j]), int(lo[j + 1])
        extra: dict[str, Any] = {}
        cls: type[Trajectory] = Trajectory
        if self.domain == "kitchen":
            from parl.data.kitchen_records import KitchenTrajectory

            cls = KitchenTrajectory
            extra["object_mask"] = f["object_mask"][sa:sb]
            extra["labels"] = f["labels"][sa:sb]
        return cls(
            **extra,
            index=int(f["index"][j]),
            seed=int(f["seed"][j]),
            instruction=f["instruction"][j].decode(),
            goal=self.schema.decode(f["goal"][j]),
            plan_length=int(f["plan_length"][j]),
            actions=[self.schema.decode(row) for row in f["action"][a:b]],
            feasible=[bool(x) for x in f["feasible"][a:b]],
            states=f["state"][sa:sb],
            low_observations=f["low_observation"][la:lb],
            low_actions=f["low_action"][la:lb],
            segments=f["segment"][sa:sb],
            success=bool(f["success"][j]),
            failure=bool(f["failure"][j]),
        )

    def __iter__(self) -> Iterator[Trajectory]:
        for i in range(len(self)):
            yield self[i]

    def samples(self) -> Iterator[Sample]:
        """Training samples, one per trajectory, reading each shard's arrays once."""
        for f, (ao, _) in zip(self._files, self._offsets, strict=True):
            states, actions = f["state"][:], f["action"][:]
            feasible, goals = f["feasible"][:], f["goal"][:]
            instructions = f["instruction"][:]
            masks = f["object_mask"][:] if "object_mask" in f else None
            for j in range(len(ao) - 1):
                a, b = int(ao[j]), int(ao[j + 1])
                yield Sample(
                    instruction=instructions[j].decode(),
                    goal=goals[j],
                    states=states[a + j : b + j + 1].astype(np.float32),
                    actions=actions[a:b],
                    feasible=feasible[a:b],
                    object_mask=None if masks is None else masks[a + j : b + j + 1],
                )

    def info(self) -> dict[str, Any]:
        """Counts, plan-length histograms and the feasible/infeasible ratio."""
        ao = [o[0] for o in self._offsets]
        n_actions = sum(int(o[-1]) for o in ao)
        feasible = self.column("feasible").astype(bool)
        executed = np.concatenate([np.diff(o) for o in ao]) if ao else np.zeros(0, int)
        n_feasible = int(feasible.sum())
        return {
            "path": str(self.path),
            "domain": self.domain,
            "setting": self.config.get("options", {}).get("setting"),
            "state_shape": list(self._files[0]["state"].shape[1:]) if self._files else [],
            "state_dtype": str(self._files[0]["state"].dtype) if self._files else "",
            "states": int(sum(f["state"].shape[0] for f in self._files)),
            "shards": len(self._files),
            "trajectories": len(self),
            "failure_trajectories": int(self.column("failure").astype(bool).sum()),
            "successful_trajectories": int(self.column("success").astype(bool).sum()),
            "abstract_actions": n_actions,
            "low_level_steps": int(sum(int(o[1][-1]) for o in self._offsets)),
            "plan_length_histogram": _hist(self.column("plan_length")),
            "executed_length_histogram": _hist(executed),
            "feasible": n_feasible,
            "infeasible": n_actions - n_feasible,
            "feasible_ratio": n_feasible / n_actions if n_actions else 0.0,
            **(self._kitchen_info() if self.domain == "kitchen" else {}),
        }

    def _kitchen_info(self) -> dict[str, Any]:
        """Scenes, and the share of feasible (state, action) labels."""
        scenes = np.unique(self.column("index")) if self._files else np.zeros(0)
        true = total = 0
        for f in self._files:
            labels = f["labels"]
            for a in range(0, labels.shape[0], 4096):
                block = labels[a : a + 4096]
                true += int(block.sum())
                total += block.size
        return {"scenes": int(len(scenes)), "label_feasible_ratio": true / total if total else 0.0}


def _hist(values: np.ndarray) -> dict[int, int]:
    return {int(k): int(v) for k, v in sorted(Counter(values.tolist()).items())}
