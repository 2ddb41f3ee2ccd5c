"""The kitchen's low-level policy: a learned selector of the segmented cloud an action acts on.

The paper's 3-D low-level policy outputs "either an object to pick, or an object to drop the
current holding object on" (a pick-and-place primitive does the rest). :class:`ObjectSelector`
reads a state's slot clouds and an abstract action's words and scores the 11 slots: for
``(pick X L)`` the cloud of the object to grasp, for ``(place X L)`` the location to put the
held object (:func:`candidate_slots`: a pick chooses among the object slots, a place among the
location slots). :meth:`parl.envs.kitchen.base.KitchenEnv.step_selected` executes the choice.

**Supervision (a)**, read from the demonstrations' own clouds (:func:`selection_targets`): the
object a step acted on is the object slot whose cloud centre moved most between the state before
and after it; a place's location is the location slot whose cloud comes nearest the moved cloud
afterwards. The slot layout (locations first, then objects) is the observation's; no names,
colours, categories or symbolic state reach the selector.

The architecture reuses the object model's parts (:mod:`parl.models.objects`): the PointNet
tokens and self-attention encoder, the action's word tokens and a cross-attention query; a
pointer head (scaled dot product of the query with each token) gives the slot logits.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from parl.errors import DatasetError, InputError
from parl.models.objects import (
    MASKED,
    Block,
    ObjectEncoder,
    ObjectModelConfig,
    WordTokens,
)
from parl.tomlconfig import load_toml_config
from parl.training.mirror import Mirror

ARCHITECTURE = "selector"
NUM_LOCATIONS = 5  # slots 0-4 of the observation layout are the locations
#: A step whose moved object moved less than this (metres) gives no target (nothing moved).
MIN_MOVE = 0.02
#: Points per cloud compared when finding where a placed object went.
NEAREST_POINTS = 64


@dataclass(frozen=True)
class SelectorConfig:
    """A selector recipe (``parl policy train-selector``); ``[model]`` is the architecture."""

    name: str = "selector"  # run name; checkpoints go to ``out_dir``
    dataset: str = ""  # kitchen dataset directory
    extra_datasets: list[str] = field(default_factory=list)  # more kitchen datasets, same schema
    max_scenes: int = 0  # the first N scenes of each dataset only (0 = all)
    out_dir: str = ""  # checkpoint directory (default runs/<name>)
    seed: int = 0  # split, batches, initialisation
    val_fraction: float = 0.05  # share of trajectories held out to measure accuracy
    epochs: int = 4  # passes over the training steps
    batch_size: int = 64  # demonstration steps per optimiser step
    lr: float = 1e-3  # Adam learning rate after warm-up
    weight_decay: float = 0.0  # Adam L2 weight decay
    warmup_epochs: float = 0.25  # linear warm-up length, then cosine decay
    min_lr_ratio: float = 0.0  # the cosine ends at lr * min_lr_ratio
    grad_clip: float = 1.0  # clip the gradient norm to this
    mirror: float = 0.5  # share of steps reflected along the counters (parl.training.mirror)
    threads: int = 2  # torch intra-op threads
    progress: bool = True  # show a tqdm progress bar
    model: ObjectModelConfig = field(default_factory=ObjectModelConfig)  # architecture ([model])

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir or f"runs/{self.name}")

    def to_json(self) -> dict[str, Any]:
        """The config as :meth:`from_dict` reads it back (the model without its schema fields)."""
        from parl.training.config import SCHEMA_FIELDS

        out = asdict(self)
        out["model"] = {k: v for k, v in self.model.to_json().items() if k not in SCHEMA_FIELDS}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SelectorConfig:
        from parl.training.config import SCHEMA_FIELDS, _table

        data = dict(data)
        model = _table(data.pop("model", {}), "[model]", ObjectModelConfig, SCHEMA_FIELDS)
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise InputError(f"unknown selector config keys: {', '.join(unknown)}")
        try:
            return cls(**data, model=ObjectModelConfig(**model))
        except (TypeError, ValueError) as exc:
            raise InputError(f"bad selector config: {exc}") from exc

    @classmethod
    def load(cls, path: str | Path) -> SelectorConfig:
        return load_toml_config(path, cls.from_dict, "selector config")


class ObjectSelector(nn.Module):
    """Observation ``[B, N, M, 6]``, mask ``[B, N]``, action ids ``[B, K]`` -> slot logits
    ``[B, N]`` (absent slots at :data:`MASKED`)."""

    def __init__(self, cfg: ObjectModelConfig) -> None:
        super().__init__()
        if cfg.vocab_size < 2:
            raise InputError("the selector needs the schema's vocabulary size (>= 2)")
        self.cfg = cfg
        self.encoder = ObjectEncoder(cfg)
        self.words = WordTokens(cfg)
        self.query = nn.Sequential(
            nn.Linear(cfg.max_tokens * cfg.dim, cfg.dim), nn.GELU(), nn.Linear(cfg.dim, cfg.dim)
        )
        self.blocks = nn.ModuleList(
            Block(cfg.dim, cfg.heads, cfg.mlp_ratio, cross=True)
            for _ in range(cfg.feasibility_layers)
        )
        self.pointer_query = nn.Sequential(nn.LayerNorm(cfg.dim), nn.Linear(cfg.dim, cfg.dim))
        self.pointer_key = nn.Linear(cfg.dim, cfg.dim)

    def forward(
        self, observation: torch.Tensor, mask: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        mask = mask.bool()
        tokens = self.encoder(observation, mask)
        q = self.query(self.words(action).flatten(-2))[:, None]
        for block in self.blocks:
            q = block(q, mask, context=tokens)
        scores = self.pointer_query(q) @ self.pointer_key(tokens).transpose(-1, -2)
        logits = scores[:, 0] * self.cfg.dim**-0.5
        return logits.masked_fill(~mask, MASKED)


def candidate_slots(pick: np.ndarray, num_slots: int = 11) -> np.ndarray:
    """The slots a verb can act on, bool ``[..., num_slots]``: a pick grasps an object (slots
    from :data:`NUM_LOCATIONS` on), a place puts the held object at a location (the first
    slots): the observation's layout, not a concept."""
    return (np.arange(num_slots) >= NUM_LOCATIONS) == np.asarray(pick)[..., None]


def selection_targets(
    before: np.ndarray,
    after: np.ndarray,
    mask_before: np.ndarray,
    mask_after: np.ndarray,
    pick: np.ndarray,
) -> np.ndarray:
    """The slot each demonstration step acted on, from its clouds: ``before``/``after`` [n, N,
    M, >=3] (xyz first), masks [n, N], ``pick`` bool [n] (else a place). -1 where no object
    moved by :data:`MIN_MOVE`."""
    centre_b = before[..., :3].astype(np.float32).mean(-2)
    centre_a = after[..., :3].astype(np.float32).mean(-2)
    moved_by = np.linalg.norm(centre_a - centre_b, axis=-1)
    present = mask_before & mask_after
    moved_by[:, :NUM_LOCATIONS] = -1.0
    moved_by[~present] = -1.0
    moved = moved_by.argmax(-1)
    rows = np.arange(len(moved))
    # where the moved cloud went: the location cloud nearest its points afterwards
    obj = after[rows, moved, :NEAREST_POINTS, :3].astype(np.float32)  # [n, P, 3]
    locs = after[:, :NUM_LOCATIONS, :: max(1, after.shape[2] // 256), :3].astype(np.float32)
    gap = np.linalg.norm(obj[:, None, :, None] - locs[:, :, None], axis=-1)  # [n, L, P, Q]
    nearest = gap.min(axis=(2, 3))
    nearest[~mask_after[:, :NUM_LOCATIONS]] = np.inf
    target = np.where(pick, moved, nearest.argmin(-1))
    return np.where(moved_by[rows, moved] >= MIN_MOVE, target, -1).astype(np.int64)


@dataclass
class SelectionSamples:
    """Demonstration steps with their target slot: state index, action row, target, and the
    trajectory each came from."""

    state: np.ndarray
    action: np.ndarray
    target: np.ndarray
    trajectory: np.ndarray


def selection_samples(data: Any, chunk: int = 64) -> SelectionSamples:
    """Every executed step of ``data``'s demonstrations (:class:`~parl.training.objects.
    KitchenData`, main trajectories: failure trajectories repeat their prefixes) whose target
    slot could be read off the clouds."""
    pick_id = data.schema.vocabulary.index("pick")
    states, actions, trajs = [], [], []
    for r in np.flatnonzero(data.main):
        for k in range(int(data.n[r])):
            if data.feasible[data.a0[r] + k]:
                states.append(data.s0[r] + k)
                actions.append(data.a0[r] + k)
                trajs.append(r)
    s, a = np.asarray(states, np.int64), np.asarray(actions, np.int64)
    target = np.empty(len(s), np.int64)
    for lo in range(0, len(s), chunk):
        i, j = s[lo : lo + chunk], a[lo : lo + chunk]
        target[lo : lo + chunk] = selection_targets(
            data.states[i], data.states[i + 1], data.masks[i], data.masks[i + 1],
            data.actions[j, 0] == pick_id,
        )  # fmt: skip
    keep = target >= 0
    if not keep.any():
        raise DatasetError("no demonstration step moved an object: nothing to learn from")
    return SelectionSamples(s[keep], a[keep], target[keep], np.asarray(trajs, np.int64)[keep])


def location_agreement(data: Any, samples: SelectionSamples) -> float:
    """The share of place targets that are the location slot the action's words name (a check
    of :func:`selection_targets` through the layout's location order; not used in training)."""
    from parl.envs.kitchen.layout import LOCATIONS

    vocab = data.schema.vocabulary
    place = data.actions[samples.action, 0] == vocab.index("place")
    named = np.full(len(samples.action), -1)
    for slot, loc in enumerate(LOCATIONS):
        named[(data.actions[samples.action] == vocab.index(loc)).any(-1)] = slot
    return float((named[place] == samples.target[place]).mean()) if place.any() else float("nan")


def _batch(
    data: Any,
    samples: SelectionSamples,
    rows: np.ndarray,
    points: int,
    rng: np.random.Generator | None,
    mirror: float = 0.0,
    mirrors: Mirror | None = None,
) -> dict:
    """Inputs of ``rows``: with ``rng`` a random subset of ``points`` points per cloud and a
    share ``mirror`` of the steps reflected (the target slot is unchanged: the same clouds)."""
    idx = samples.state[rows]
    actions = data.actions[samples.action[rows]]
    pick = actions[:, 0] == data.schema.vocabulary.index("pick")
    sub = rng.choice(data.states.shape[2], points, replace=False) if rng is not None else None
    clouds = data.states[idx][:, :, sub] if sub is not None else data.states[idx][:, :, :points]
    clouds = clouds.astype(np.float32)
    if rng is not None and mirror > 0 and mirrors is not None:
        flip = rng.random(len(rows)) < mirror
        clouds[flip] = Mirror.clouds(clouds[flip])
        actions = np.where(flip[:, None], mirrors.tokens[actions], actions)
    return {
        "candidates": torch.as_tensor(candidate_slots(pick, data.masks.shape[1])),
        "observation": torch.as_tensor(clouds),
        "mask": torch.as_tensor(data.masks[idx]),
        "action": torch.as_tensor(actions),
        "target": torch.as_tensor(samples.target[rows]),
    }


class _Loss(nn.Module):
    def __init__(self, model: ObjectSelector) -> None:
        super().__init__()
        self.model = model

    def forward(self, b: dict[str, torch.Tensor]) -> torch.Tensor:
        logits = self.model(b["observation"], b["mask"], b["action"])
        logits = logits.masked_fill(~b["candidates"], MASKED)
        return nn.functional.cross_entropy(logits, b["target"])


def accuracy(model: ObjectSelector, data: Any, samples: SelectionSamples, rows: np.ndarray):
    """The share of ``rows`` whose best-scored slot is the target."""
    hits = 0
    with torch.no_grad():
        for lo in range(0, len(rows), 256):
            b = _batch(data, samples, rows[lo : lo + 256], model.cfg.encoder_points, None)
            logits = model(b["observation"], b["mask"], b["action"])
            best = logits.masked_fill(~b["candidates"], MASKED).argmax(-1)
            hits += int((best == b["target"]).sum())
    return hits / max(1, len(rows))


def train_selector(cfg: SelectorConfig, resume: bool = False) -> Path:
    """Train ``cfg``; returns ``<run_dir>/last.pt`` (written after every epoch, resumable)."""
    from parl.training.data import split
    from parl.training.loop import optimiser, restore_run, save_run, start_process, train_epoch

    world, rank = start_process(cfg)
    from parl.training.objects import load_kitchen_datasets

    data = load_kitchen_datasets(cfg.dataset, cfg.extra_datasets, cfg.max_scenes)
    samples = selection_samples(data)
    train_traj, val_traj = split(len(data), cfg.val_fraction, cfg.seed)
    is_val = np.isin(samples.trajectory, val_traj)
    train_rows, val_rows = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    mcfg = ObjectModelConfig(
        **{**cfg.model.to_json(), "vocab_size": len(data.schema.vocabulary),
           "max_tokens": data.actions.shape[1]}
    )  # fmt: skip
    model = ObjectSelector(mcfg)
    net = _Loss(model)
    mirrors = Mirror.of(data.schema)
    opt, sched, steps = optimiser(model, cfg, len(train_rows), world)
    last = cfg.run_dir / "last.pt"
    start, history, best, elapsed = 0, [], -1.0, 0.0
    if resume and last.exists():
        ckpt = load_selector_checkpoint(last)
        model.load_state_dict(ckpt["model"])
        start, history, best, elapsed = restore_run(ckpt, opt, sched, score="val_accuracy")
    agreement = location_agreement(data, samples)
    print(
        f"{cfg.name}: {len(train_rows)} train / {len(val_rows)} val steps, place targets naming"
        f" the action's location {agreement:.3f}, epochs {start}..{cfg.epochs}",
        file=sys.stderr,
    )
    data_info = {
        "path": cfg.dataset,
        "extra_datasets": list(cfg.extra_datasets),
        "scenes": cfg.max_scenes or None,
        "train_steps": int(len(train_rows)),
        "val_steps": int(len(val_rows)),
        "place_target_agreement": agreement,
    }
    for epoch in range(start, cfg.epochs):
        t0 = time.perf_counter()
        loss, _ = train_epoch(
            net, list(model.parameters()), opt, sched, cfg, train_rows, epoch, steps,
            lambda rows, rng: _batch(
                data, samples, rows, mcfg.encoder_points, rng, cfg.mirror, mirrors
            ),
            lambda out: out, rank, world,
        )  # fmt: skip
        model.eval()
        val = accuracy(model, data, samples, val_rows)
        model.train()
        elapsed += time.perf_counter() - t0
        history.append({"epoch": epoch + 1, "train_loss": loss, "val_accuracy": val})
        print(f"epoch {epoch + 1}: loss {loss:.4f} val accuracy {val:.4f} ({elapsed:.0f} s)",
              file=sys.stderr)  # fmt: skip
        best = save_run(
            cfg.run_dir, ARCHITECTURE, val, best, model=model, opt=opt, sched=sched,
            epoch=epoch + 1, model_config=mcfg.to_json(), schema=data.schema.to_json(),
            config=cfg.to_json(), data=data_info, history=history, train_seconds=elapsed,
        )  # fmt: skip
    return last


def load_selector_checkpoint(path: str | Path) -> dict[str, Any]:
    from parl.training.checkpoint import load_checkpoint

    return load_checkpoint(path, ARCHITECTURE)


def selector_from_checkpoint(ckpt: dict[str, Any]) -> ObjectSelector:
    model = ObjectSelector(ObjectModelConfig.from_json(ckpt["model_config"]))
    model.load_state_dict(ckpt["model"])
    return model.eval()
