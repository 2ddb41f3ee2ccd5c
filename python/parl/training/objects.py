"""Train the kitchen object model: ``parl train training/kitchen/<setting>.toml`` (a recipe with
``architecture = "objects"``), or ``torchrun --nproc_per_node N -m parl.training.objects CONFIG``.

Read top to bottom: data (kitchen shards -> flat arrays under the discovered schema) -> batches of
random trajectory suffixes -> the rolled loss -> the epoch loop with validation F1 and
checkpoints -> :func:`feasibility_f1`, the per-depth F1 that the kitchen F1 table reports.

Loss of a suffix ``s_k .. s_{k+m}`` with actions ``a_k .. a_{k+m-1}`` (as for the grid model)::

    z_0 = phi(s_k);  z_{i+1} = T(z_i, a_{k+i})
    latent      = mean over feasible steps of mean((z_{i+1} - phi(s_{k+i+1}))^2)   (target detached)
    feasibility = mean over steps of focal(f(z_i, a_{k+i}), feasible_{k+i})
    dense       = mean over reached states x D drawn actions of focal(f(z_i, a), label(s_i, a))
    loss = latent_weight * latent + feasibility + dense_weight * dense

The dense labels are the simulator's outcome of every action in every stored state (supervision
(b)); actions naming a withheld combination are never drawn. Nothing else is supervised: no
colour, category or location label reaches the model.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from parl.actions import ActionSchema
from parl.errors import DatasetError, InputError
from parl.models.objects import ObjectModel, ObjectModelConfig
from parl.training.checkpoint import check_state_dict, load_checkpoint
from parl.training.config import ObjectTrainConfig
from parl.training.data import allowed_actions, check_vocabulary, dataset_hash, discover, split
from parl.training.loop import optimiser, restore_run, save_run, start_process, train_epoch
from parl.training.losses import combine, f1, focal_loss, to_tensors

ARCHITECTURE = "objects"


@dataclass
class KitchenData:
    """Flat arrays over all trajectories; trajectory ``i`` owns states ``s0[i]:s0[i] + n[i] + 1``
    and actions ``a0[i]:a0[i] + n[i]``.

    ``states`` float16 [S, N, M, 6]; ``masks`` bool [S, N]; ``labels`` bool [S, A] (every schema
    action, in the model schema's order); ``actions`` int64 [Aa, K] model token ids,
    ``feasible`` bool [Aa]; ``main`` bool per trajectory (not a failure trajectory).
    """

    schema: ActionSchema
    states: np.ndarray
    masks: np.ndarray
    labels: np.ndarray
    actions: np.ndarray
    feasible: np.ndarray
    s0: np.ndarray
    a0: np.ndarray
    n: np.ndarray
    main: np.ndarray
    collection: dict[str, Any]

    def __len__(self) -> int:
        return len(self.n)


def load_kitchen(
    path: str | Path,
    schema: ActionSchema | None = None,
    limit: int = 0,
    scenes: int = 0,
) -> KitchenData:
    """Read a kitchen dataset into memory under ``schema`` (discovered from its goals and actions
    when ``None``): its first ``limit`` trajectories (0 = all), or those of its first ``scenes``
    scenes (0 = all; their shards must be complete, the rest of the collection need not be)."""
    from parl.data.dataset import Dataset, shard_name

    with Dataset(path, partial=scenes > 0) as ds:
        if scenes:
            limit = _scene_prefix(ds, scenes, shard_name)
        if ds.domain != "kitchen":
            raise DatasetError(f"{path} is a {ds.domain} dataset; the object model needs kitchen")
        if schema is None:
            schema = discover(ds)
        try:  # the dataset's label columns -> the model schema's action order
            order = np.asarray([ds.schema.action_index[a] for a in schema.actions], np.int64)
        except KeyError as exc:
            raise DatasetError(
                f"{path}: the schema names an action the dataset lacks: {exc}"
            ) from None
        remap: dict[tuple[int, ...], list[int]] = {}
        parts: dict[str, list[np.ndarray]] = {k: [] for k in ("st", "m", "l", "a", "f", "ao", "n")}
        main: list[np.ndarray] = []
        n_states = n_actions = 0
        s0: list[np.ndarray] = []
        for f, count, _ in ds.prefix(limit):
            ao = f["action_offset"][: count + 1]
            last_state = int(ao[count]) + count
            rows = f["action"][: ao[count]]
            tokens = np.zeros_like(rows)
            for i, row in enumerate(map(tuple, rows)):
                if row not in remap:
                    action = ds.schema.decode(row)
                    if action not in schema.action_index:
                        raise DatasetError(f"{path}: action {action} is outside the schema")
                    remap[row] = schema.tokens(action)
                tokens[i] = remap[row]
            parts["st"].append(f["state"][:last_state])
            parts["m"].append(f["object_mask"][:last_state].astype(bool))
            parts["l"].append(f["labels"][:last_state][:, order])
            parts["a"].append(tokens)
            parts["f"].append(f["feasible"][: ao[count]].astype(bool))
            parts["n"].append(np.diff(ao))
            parts["ao"].append(ao[:-1] + n_actions)
            s0.append(ao[:-1] + np.arange(count) + n_states)
            main.append(~f["failure"][:count].astype(bool))
            n_states += last_state
            n_actions += int(ao[count])
        collection = ds.config
    if not parts["n"]:
        raise DatasetError(f"{path} holds no trajectory")
    data = KitchenData(
        schema=schema,
        states=np.concatenate(parts["st"]),
        masks=np.concatenate(parts["m"]),
        labels=np.concatenate(parts["l"]),
        actions=np.concatenate(parts["a"]).astype(np.int64),
        feasible=np.concatenate(parts["f"]),
        s0=np.concatenate(s0).astype(np.int64),
        a0=np.concatenate(parts["ao"]).astype(np.int64),
        n=np.concatenate(parts["n"]).astype(np.int64),
        main=np.concatenate(main),
        collection=collection,
    )
    keep = data.n > 0
    if not keep.any():
        raise DatasetError(f"{path} holds no trajectory with an action")
    data.s0, data.a0, data.n, data.main = (
        data.s0[keep],
        data.a0[keep],
        data.n[keep],
        data.main[keep],
    )
    return data


def _scene_prefix(ds, scenes: int, shard_name) -> int:
    """The number of trajectories of a dataset's first ``scenes`` scenes, after checking that
    the shards holding them are all there."""
    size = int(ds.config.get("shard_size", 0)) or 1
    total = int(ds.config.get("num_scenes", 0))
    if total and scenes > total:
        raise DatasetError(f"{ds.path} has {total} scenes; {scenes} were asked for")
    needed = [shard_name(i) for i in range(-(-scenes // size))]
    missing = [n for n in needed if not (Path(ds.path) / n).exists()]
    if missing:
        raise DatasetError(
            f"{ds.path}: the first {scenes} scenes need shards {needed[0]}..{needed[-1]};"
            f" {len(missing)} are missing (e.g. {missing[0]}): resume the collection"
        )
    index = ds.column("index")
    return int((index < scenes).sum()) if len(index) else 0


def load_kitchen_datasets(
    dataset: str | Path, extra: list[str] | tuple[str, ...] = (), scenes: int = 0, limit: int = 0
) -> KitchenData:
    """``dataset`` and the ``extra`` datasets (read under its schema), each its first
    ``scenes`` scenes (0 = all; ``limit`` trajectories of ``dataset``), as one KitchenData."""
    data = load_kitchen(dataset, limit=limit, scenes=scenes)
    if extra:
        data = concat_kitchen([data, *(load_kitchen(p, data.schema, scenes=scenes) for p in extra)])
    return data


def concat_kitchen(parts: list[KitchenData]) -> KitchenData:
    """One :class:`KitchenData` of several loaded under one schema, in order (the collection is
    the first's, with the others' under ``extra``)."""
    first = parts[0]
    if any(p.schema != first.schema for p in parts):
        raise DatasetError("datasets trained on together must share one action schema")
    s_shift = np.cumsum([0] + [len(p.states) for p in parts[:-1]])
    a_shift = np.cumsum([0] + [len(p.actions) for p in parts[:-1]])
    cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in
           ("states", "masks", "labels", "actions", "feasible", "n", "main")}  # fmt: skip
    return KitchenData(
        schema=first.schema,
        s0=np.concatenate([p.s0 + k for p, k in zip(parts, s_shift, strict=True)]),
        a0=np.concatenate([p.a0 + k for p, k in zip(parts, a_shift, strict=True)]),
        collection={**first.collection, "extra": [p.collection for p in parts[1:]]},
        **cat,
    )


@dataclass
class KitchenBatch:
    """Padded suffixes: ``states`` float32 [B, T + 1, N, P, 6]; ``masks`` bool [B, T + 1, N];
    ``actions`` int64 [B, T, K]; ``feasible``, ``step_mask`` bool [B, T]; ``state_mask`` bool
    [B, T + 1] (states the rolled latent reaches); ``dense_actions`` int64 [B, T + 1, D, K] with
    ``dense_labels`` bool [B, T + 1, D]."""

    states: np.ndarray
    masks: np.ndarray
    actions: np.ndarray
    feasible: np.ndarray
    step_mask: np.ndarray
    state_mask: np.ndarray
    dense_actions: np.ndarray
    dense_labels: np.ndarray


def _draw_feasible(
    rng: np.random.Generator, pos: np.ndarray, n: int, fallback: np.ndarray
) -> np.ndarray:
    """``n`` feasible action indices per state of ``pos`` (bool [B, T + 1, A]), uniformly
    (the argmax of random keys over the positives); ``fallback`` [B, T + 1, n] where none is."""
    keys = rng.random((*pos.shape[:2], n, pos.shape[2])) * pos[:, :, None]
    return np.where(pos.any(-1, keepdims=True), keys.argmax(-1), fallback)


def make_batch(
    data: KitchenData,
    rows: np.ndarray,
    rng: np.random.Generator | None,
    max_suffix: int,
    dense: int,
    choices: np.ndarray,
    positives: float = 0.5,
    points: int | None = None,
    jitter: bool = True,
) -> KitchenBatch:
    """A suffix of each trajectory in ``rows`` (random with ``rng``, else from its start).

    ``dense`` actions per state are drawn among ``choices`` (with ``rng``; a share ``positives``
    of them among the feasible ones), or all of ``choices`` in order when ``rng`` is None.
    ``points``: read that many points of each cloud (all by default): a random subset with
    ``rng`` and ``jitter``, else the first ones (those the encoder reads).
    """
    n = data.n[rows]
    start = np.zeros(len(rows), np.int64) if rng is None else rng.integers(0, n)
    length = np.minimum(n - start, max_suffix)
    B, T = len(rows), int(length.max())
    N, M = data.states.shape[1:3]
    P = M if points is None else points
    pick = np.arange(P) if rng is None or not jitter else rng.choice(M, P, replace=False)
    K = data.actions.shape[1]
    states = np.zeros((B, T + 1, N, P, 6), np.float32)
    masks = np.zeros((B, T + 1, N), bool)
    labels = np.zeros((B, T + 1, data.labels.shape[1]), bool)
    actions = np.zeros((B, T, K), np.int64)
    feasible = np.zeros((B, T), bool)
    step_mask = np.zeros((B, T), bool)
    state_mask = np.zeros((B, T + 1), bool)
    for b, (r, k, m) in enumerate(zip(rows, start, length, strict=True)):
        s, a = data.s0[r] + k, data.a0[r] + k
        states[b, : m + 1] = data.states[s : s + m + 1][:, :, pick]
        masks[b, : m + 1] = data.masks[s : s + m + 1]
        labels[b, : m + 1] = data.labels[s : s + m + 1]
        actions[b, :m] = data.actions[a : a + m]
        feasible[b, :m] = data.feasible[a : a + m]
        step_mask[b, :m] = True
        state_mask[b, 0] = True
        state_mask[b, 1 : m + 1] = np.cumprod(feasible[b, :m]).astype(bool)
    table = np.asarray(data.schema.token_table, np.int64)
    if rng is None:
        idx = np.broadcast_to(choices, (B, T + 1, len(choices)))
    else:
        idx = choices[rng.integers(0, len(choices), size=(B, T + 1, dense))]
        n_pos = int(round(dense * positives))
        if n_pos:
            allowed = np.zeros(labels.shape[2], bool)
            allowed[choices] = True
            idx[:, :, :n_pos] = _draw_feasible(rng, labels & allowed, n_pos, idx[:, :, :n_pos])
    dense_labels = np.take_along_axis(labels, idx, axis=2)
    return KitchenBatch(
        states, masks, actions, feasible, step_mask, state_mask, table[idx], dense_labels
    )


class ObjectRollout(nn.Module):
    """The object model rolled along a batch of suffixes; returns loss sums and the logits."""

    def __init__(self, model: ObjectModel, gamma: float) -> None:
        super().__init__()
        self.model, self.gamma = model, gamma

    def forward(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        enc, trans, feas = self.model.encoder, self.model.transition, self.model.feasibility
        B, T1 = b["state_mask"].shape
        flat = b["state_mask"].reshape(-1)
        obs = b["states"].reshape(B * T1, *b["states"].shape[2:])[flat]
        masks = b["masks"].reshape(B * T1, -1)[flat]
        codes = enc(obs, masks)
        targets = codes.new_zeros(B * T1, *codes.shape[1:])
        targets[flat] = codes
        targets = targets.view(B, T1, *codes.shape[1:])
        mask = b["masks"][:, 0]
        z = targets[:, 0]
        latent_err, step_logits, dense_logits = [], [], []
        for i in range(T1):
            dense_logits.append(feas.logits(z, mask, feas.queries(b["dense_actions"][:, i])))
            if i == T1 - 1:
                break
            step_logits.append(feas.logits(z, mask, feas.queries(b["actions"][:, i])[:, None]))
            z = trans(z, mask, b["actions"][:, i])
            latent_err.append((z - targets[:, i + 1].detach()).pow(2).flatten(1).mean(1))
        out: dict[str, torch.Tensor] = {}
        lat_mask = b["state_mask"][:, 1:].float()
        if latent_err:
            out["latent_sum"] = (torch.stack(latent_err, 1) * lat_mask).sum()
            out["step_logits"] = torch.cat(step_logits, 1)
        else:
            out["latent_sum"] = z.new_zeros(())
            out["step_logits"] = z.new_zeros(B, 0)
        out["latent_count"] = lat_mask.sum()
        step_mask = b["step_mask"].float()
        loss = focal_loss(out["step_logits"], b["feasible"].float(), self.gamma)
        out["feas_sum"] = (loss * step_mask).sum()
        out["feas_count"] = step_mask.sum()
        out["dense_logits"] = torch.stack(dense_logits, 1)
        dmask = b["state_mask"].float()[:, :, None].expand_as(out["dense_logits"])
        loss = focal_loss(out["dense_logits"], b["dense_labels"].float(), self.gamma)
        out["dense_sum"] = (loss * dmask).sum()
        out["dense_count"] = dmask.sum()
        return out


@torch.no_grad()
def feasibility_f1(
    model: ObjectModel,
    data: KitchenData,
    rows: np.ndarray,
    choices: np.ndarray,
    points: int,
    horizon: int = 6,
    batch: int = 16,
    device: str | torch.device = "cpu",
) -> dict[str, Any]:
    """F1 of the feasibility of every action in ``choices`` at every state that whole
    trajectories ``rows`` reach, the latent rolled from their first state only (``depth`` ``i``:
    the state after ``i`` actions, the appendix's ``k + i``); also the latent L2 error."""
    rollout = ObjectRollout(model, 0.0).eval()
    counts = np.zeros((horizon + 1, 3))
    latent = np.zeros(2)
    for lo in range(0, len(rows), batch):
        b = to_tensors(
            make_batch(data, rows[lo : lo + batch], None, horizon, 0, choices, points=points),
            device,
        )
        out = rollout(b)
        pred, y = out["dense_logits"] > 0, b["dense_labels"]
        m = b["state_mask"][:, :, None]
        for d in range(pred.shape[1]):
            p, t, k = pred[:, d], y[:, d], m[:, d]
            counts[d] += [int((p & t & k).sum()), int((p & ~t & k).sum()), int((~p & t & k).sum())]
        latent += [float(out["latent_sum"]), float(out["latent_count"])]
    by_depth = [f1(*c) if c.sum() else None for c in counts]
    return {
        "f1": f1(*counts.sum(0)),
        "f1_by_depth": by_depth,
        "counts_by_depth": counts.astype(int).tolist(),
        "latent": latent[0] / max(1.0, latent[1]),
    }


def model_config(cfg: ObjectTrainConfig, schema: ActionSchema, data: KitchenData):
    try:
        return replace(
            cfg.model,
            vocab_size=len(schema.vocabulary),
            max_tokens=schema.max_tokens,
            num_slots=data.states.shape[1],
            num_points=data.states.shape[2],
        )
    except ValueError as exc:
        raise InputError(f"[model] does not fit the dataset: {exc}") from exc


def withheld(collection: dict[str, Any]) -> list[str]:
    """The concept combinations a collection withheld ("red bowl")."""
    return list((collection.get("options") or {}).get("withhold") or [])


def train(
    cfg: ObjectTrainConfig,
    resume: bool = False,
    stop_after: int | None = None,
    keep_model: bool = False,
) -> Any:
    """Train ``cfg``; returns ``<run_dir>/last.pt`` (the trained model with ``keep_model``).
    ``resume`` continues from it; ``stop_after`` ends this run after so many epochs (the
    schedule still spans ``cfg.epochs``)."""
    # --- setup: processes, threads, seeds
    world, rank = start_process(cfg)
    run_dir = cfg.run_dir
    last = run_dir / "last.pt"

    # --- data
    t0 = time.perf_counter()
    data = load_kitchen_datasets(
        cfg.dataset, cfg.extra_datasets, cfg.max_scenes, cfg.max_trajectories
    )
    check_vocabulary(data.schema, cfg.vocabulary, cfg.dataset)
    train_rows, val_rows = split(len(data), cfg.val_fraction, cfg.seed)
    choices = allowed_actions(data.schema, withheld(data.collection))
    data_info = {
        "path": str(cfg.dataset),
        "hash": dataset_hash(cfg.dataset),
        "extra_datasets": [{"path": p, "hash": dataset_hash(p)} for p in cfg.extra_datasets],
        "trajectories": len(data),
        "train_trajectories": len(train_rows),
        "val_trajectories": len(val_rows),
        "states": int(len(data.states)),
        "scenes": cfg.max_scenes or data.collection.get("num_scenes"),
        "abstract_actions": int(len(data.actions)),
        "infeasible_actions": int((~data.feasible).sum()),
        "collection": data.collection,
    }

    # --- model, optimiser, schedule
    mcfg = model_config(cfg, data.schema, data)
    model = ObjectModel(mcfg)
    device = torch.device("cuda", torch.cuda.current_device()) if cfg.device == "cuda" else "cpu"
    model.to(device)
    rollout = ObjectRollout(model, cfg.focal_gamma)
    net: nn.Module = rollout
    if world > 1:
        ids = [device.index] if cfg.device == "cuda" else None  # type: ignore[union-attr]
        net = nn.parallel.DistributedDataParallel(rollout, device_ids=ids)
    opt, sched, steps_per_epoch = optimiser(model, cfg, len(train_rows), world)

    # --- resume
    start_epoch, history, best, elapsed = 0, [], -1.0, 0.0
    if resume and last.exists():
        ckpt = load_object_checkpoint(last)
        check_vocabulary(data.schema, ckpt["schema"]["vocabulary"], cfg.dataset)
        check_state_dict(model, ckpt["model"], str(last))
        model.load_state_dict(ckpt["model"])
        start_epoch, history, best, elapsed = restore_run(ckpt, opt, sched)
    if rank == 0:
        print(
            f"{cfg.name}: {len(train_rows)} train / {len(val_rows)} val trajectories,"
            f" {len(data.states)} states (loaded in {time.perf_counter() - t0:.1f} s),"
            f" {world} process(es), {sum(p.numel() for p in model.parameters())} parameters,"
            f" epochs {start_epoch}..{cfg.epochs}",
            file=sys.stderr,
        )

    # --- epochs
    end = cfg.epochs if stop_after is None else min(cfg.epochs, start_epoch + stop_after)

    def batch(rows: np.ndarray, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        b = make_batch(
            data, rows, rng, cfg.max_suffix, cfg.dense_actions, choices,
            cfg.dense_positives, mcfg.encoder_points, cfg.points_jitter,
        )  # fmt: skip
        return to_tensors(b, device)

    for epoch in range(start_epoch, end):
        loss, seconds = train_epoch(
            net, list(model.parameters()), opt, sched, cfg, train_rows, epoch, steps_per_epoch,
            batch, lambda out: combine(out, cfg), rank, world,
        )  # fmt: skip
        elapsed += seconds
        model.eval()
        val = feasibility_f1(model, data, val_rows, choices, mcfg.encoder_points, device=device)
        model.train()
        record = {
            "epoch": epoch + 1,
            "train_loss": loss,
            "seconds": elapsed,
            "f1_dense": val["f1"],
            "f1_by_depth": val["f1_by_depth"],
            "val_latent": val["latent"],
        }
        history.append(record)
        if rank == 0:
            depth = " ".join("-" if v is None else f"{v:.3f}" for v in val["f1_by_depth"])
            print(
                f"epoch {epoch + 1}: train {record['train_loss']:.4f} latent {val['latent']:.4f}"
                f" f1_dense {val['f1']:.4f} by depth {depth} ({elapsed:.0f} s)",
                file=sys.stderr,
            )
            best = save_run(
                run_dir, ARCHITECTURE, val["f1"], best, model=model, opt=opt, sched=sched,
                epoch=epoch + 1, model_config=mcfg.to_json(), schema=data.schema.to_json(),
                config=cfg.to_json(), data=data_info, history=history, train_seconds=elapsed,
                world_size=world,
            )  # fmt: skip
        if world > 1:
            dist.barrier()
    return model if keep_model else last


def load_object_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint of the object model (:func:`parl.training.checkpoint.load_checkpoint`)."""
    return load_checkpoint(path, ARCHITECTURE)


def object_model_from_checkpoint(ckpt: dict[str, Any], where: str) -> tuple[ObjectModel, Any]:
    """The trained model and its schema."""
    model = ObjectModel(ObjectModelConfig.from_json(ckpt["model_config"]))
    check_state_dict(model, ckpt["model"], where)
    model.load_state_dict(ckpt["model"])
    return model.eval(), ActionSchema.from_json(ckpt["schema"])


def main(argv: list[str] | None = None) -> None:
    """``python -m parl.training.objects CONFIG [--resume] [--dataset=D] [--out-dir=O]
    [--epochs=N] [--dump-params]`` (what torchrun runs); ``--dump-params`` writes each rank's
    final parameters to ``<run dir>/params-rank<r>.pt``."""
    from parl.training.loop import dump_parameters, worker_arguments

    args = sys.argv[1:] if argv is None else argv
    cfg, options = worker_arguments(args, str(main.__doc__), ObjectTrainConfig)
    model = train(cfg, resume="resume" in options, keep_model=True)
    if "dump-params" in options:
        dump_parameters(model, cfg.run_dir)
    if dist.is_initialized():
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
