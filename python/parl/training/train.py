"""Train the BabyAI grid model: ``parl train CONFIG`` or ``torchrun --nproc_per_node N -m
parl.training.train CONFIG`` (DDP over gloo; every process sees a different share of each epoch).

Read top to bottom: setup -> data -> model -> optimiser and schedule -> (resume) -> epochs of
(random suffixes, rolled transition, loss, clipped Adam step) -> validation -> checkpoint.

Loss of one batch of trajectory suffixes ``s_k .. s_{k+m}``, actions ``a_k .. a_{k+m-1}``::

    z_0 = phi(s_k);  z_{i+1} = T(z_i, a_{k+i})
    latent      = mean over feasible steps  of mean((z_{i+1} - phi(s_{k+i+1}))^2)
    feasibility = mean over steps           of focal(f(z_i, a_{k+i}), feasible_{k+i})
    dense       = mean over reached states x D drawn actions a of focal(f(z_i, a), label(s_i, a))
    reach       = mean over reached states  of BCE(flood channels of z_i, reachability(s_{k+i}))
    loss = latent_weight * latent + feasibility + dense_weight * dense + reach_weight * reach

The L2 target ``phi(s')`` is detached: with gradient on both sides the cheapest way to lower the
L2 term is to shrink every latent towards one point. The reach term supervises the flood with the
true reachability maps, privileged information (``reach_weight = 0`` trains without it).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import nn

from parl.errors import InputError
from parl.models.grid import GridModel, GridModelConfig
from parl.training.checkpoint import (
    CheckpointError,
    check_state_dict,
    check_training_options,
    load_checkpoint,
    read_model_config,
)
from parl.training.config import TrainConfig
from parl.training.data import (
    Trajectories,
    allowed_actions,
    check_vocabulary,
    concat,
    dataset_hash,
    load_trajectories,
    make_batch,
    split,
)
from parl.training.loop import optimiser, restore_run, save_run, start_process, train_epoch
from parl.training.losses import combine, f1, focal_loss, to_tensors


class Rollout(nn.Module):
    """The model rolled along a batch of suffixes; returns the loss terms and the logits."""

    def __init__(self, model: GridModel, gamma: float, reach: bool = False) -> None:
        super().__init__()
        self.model, self.gamma, self.reach = model, gamma, reach

    def forward(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        enc, trans, feas = self.model.encoder, self.model.transition, self.model.feasibility
        B, T1 = b["state_mask"].shape
        D = b["dense_actions"].shape[2]
        # phi of every reached state (the targets), computed once, padding skipped
        flat = b["state_mask"].reshape(-1)
        obs = b["states"].reshape(B * T1, *b["states"].shape[2:])[flat].float()
        codes = enc(obs)
        targets = codes.new_zeros(B * T1, *codes.shape[1:])
        targets[flat] = codes
        targets = targets.view(B, T1, *codes.shape[1:])
        z = targets[:, 0]
        latent_err, step_logits, dense_logits, rolled = [], [], [], []
        for i in range(T1):
            rolled.append(z)
            projected = feas.project(z)
            if D:
                dense_logits.append(feas.head_many(projected, b["dense_actions"][:, i]))
            if i == T1 - 1:
                break
            step_logits.append(feas.head(projected, b["actions"][:, i]))
            z = trans(z, b["actions"][:, i])
            latent_err.append((z - targets[:, i + 1].detach()).pow(2).flatten(1).mean(1))
        out: dict[str, torch.Tensor] = {}
        lat_mask = b["state_mask"][:, 1:].float()
        out["latent_sum"] = (torch.stack(latent_err, 1) * lat_mask).sum()
        out["latent_count"] = lat_mask.sum()
        step_mask = b["step_mask"].float()
        out["step_logits"] = torch.stack(step_logits, 1)
        out["feas_sum"] = (
            focal_loss(out["step_logits"], b["feasible"].float(), self.gamma) * step_mask
        ).sum()
        out["feas_count"] = step_mask.sum()
        if self.reach:
            pred = torch.stack(rolled, 1)[..., -2:].clamp(1e-6, 1 - 1e-6)
            bce = F.binary_cross_entropy(pred, b["reach"].float(), reduction="none")
            rmask = b["state_mask"].float()[:, :, None, None, None]
            out["reach_sum"] = (bce * rmask).sum() / bce[0, 0].numel()
            out["reach_count"] = b["state_mask"].float().sum()
        if D:
            out["dense_logits"] = torch.stack(dense_logits, 1)  # [B, T1, D]
            dmask = b["state_mask"].float()[:, :, None].expand(B, T1, D)
            loss = focal_loss(out["dense_logits"], b["dense_labels"].float(), self.gamma)
            out["dense_sum"] = (loss * dmask).sum()
            out["dense_count"] = dmask.sum()
        return out


@torch.no_grad()
def evaluate(
    rollout: Rollout, data: Trajectories, rows: np.ndarray, cfg: TrainConfig, rank: int, world: int
) -> dict[str, float]:
    """Validation loss and feasibility F1 over whole held-out trajectories (rolled from s_0).

    ``f1`` scores the dataset's labelled actions, ``f1_dense`` every schema action in every
    state the rolled latent reaches (what the planner asks). Sums are all-reduced over ranks.
    """
    rollout.eval()
    mine = rows[rank::world]
    # latent sum/count, feasibility sum/count, dense sum/count, tp fp fn, dense tp fp fn, correct,
    # reach sum
    sums = torch.zeros(14, dtype=torch.float64)
    horizon = int(data.n.max())
    for lo in range(0, len(mine), 64):
        batch = make_batch(data, mine[lo : lo + 64], None, horizon, 0, every_action=True)
        b = to_tensors(batch)
        out = rollout(b)
        pred, y, m = out["step_logits"] > 0, b["feasible"], b["step_mask"]
        dpred, dy = out["dense_logits"] > 0, b["dense_labels"]
        dm = b["state_mask"][:, :, None].expand_as(dpred)
        terms = [out[k] for k in ("latent_sum", "latent_count", "feas_sum", "feas_count")]
        terms += [out["dense_sum"], out["dense_count"]]
        terms += [(pred & y & m).sum(), (pred & ~y & m).sum(), (~pred & y & m).sum()]
        terms += [(dpred & dy & dm).sum(), (dpred & ~dy & dm).sum(), (~dpred & dy & dm).sum()]
        terms += [((dpred == dy) & dm).sum(), out.get("reach_sum", torch.zeros(()))]
        sums += torch.tensor([float(t) for t in terms], dtype=torch.float64)
    if world > 1:
        dist.all_reduce(sums)
    s = sums.tolist()
    rollout.train()
    latent = s[0] / max(1, s[1])
    feas = s[2] / max(1, s[3])
    dense = s[4] / max(1, s[5])
    reach = s[13] / max(1, s[5] / len(data.schema.actions))
    return {
        "val_loss": cfg.latent_weight * latent
        + feas
        + cfg.dense_weight * dense
        + cfg.reach_weight * reach,
        "val_latent": latent,
        "val_feasibility": feas,
        "val_dense": dense,
        "f1": f1(s[6], s[7], s[8]),
        "f1_dense": f1(s[9], s[10], s[11]),
        "accuracy_dense": s[12] / max(1, s[5]),
        "val_reach": reach,
    }


def model_config(cfg: TrainConfig, schema: Any) -> GridModelConfig:
    """The recipe's architecture with the schema's vocabulary size and words per action."""
    try:
        return replace(cfg.model, vocab_size=len(schema.vocabulary), max_tokens=schema.max_tokens)
    except ValueError as exc:
        raise InputError(f"[model] does not fit the dataset's schema: {exc}") from exc


def train(cfg: TrainConfig, resume: bool = False, stop_after: int | None = None) -> Path:
    """Train ``cfg``; returns the path of the last checkpoint (``<run_dir>/last.pt``).

    ``resume`` continues from that checkpoint; ``stop_after`` ends this run after so many epochs
    (the schedule still spans ``cfg.epochs``, so a resumed run continues it identically).
    """
    return train_model(cfg, resume, stop_after)[1]


def train_model(
    cfg: TrainConfig, resume: bool = False, stop_after: int | None = None
) -> tuple[GridModel, Path]:
    """:func:`train`, also returning this process's trained model."""
    # --- setup: processes, threads, seeds
    world, rank = start_process(cfg)
    run_dir = cfg.run_dir
    last = run_dir / "last.pt"

    # --- data: re-tokenised to the discovered schema, every action labelled in every state
    t0 = time.perf_counter()
    data = load_trajectories(cfg.dataset, limit=cfg.max_trajectories)
    check_vocabulary(data.schema, cfg.vocabulary, cfg.dataset)
    extras = [_extra_info(path, data.schema) for path in cfg.extra_datasets]
    if extras:
        data = concat([data, *(part for part, _ in extras)])
    train_rows, val_rows = split(len(data), cfg.val_fraction, cfg.seed)
    data_info: dict[str, Any] = {
        "path": str(cfg.dataset),
        "hash": dataset_hash(cfg.dataset),
        "trajectories": len(data),
        "train_trajectories": len(train_rows),
        "val_trajectories": len(val_rows),
        "abstract_actions": int(len(data.actions)),
        "infeasible_actions": int((~data.feasible).sum()),
    }
    try:
        from parl.data.dataset import Dataset

        with Dataset(cfg.dataset) as ds:
            data_info["collection"] = ds.config
    except Exception:  # noqa: BLE001 - a shard file has no meta; the hash still identifies it
        pass

    if extras:
        data_info["extra_datasets"] = [info for _, info in extras]
    withhold = data_info.get("collection", {}).get("options", {}).get("withhold", [])
    choices = allowed_actions(data.schema, list(withhold))

    # --- model, optimiser, schedule
    mcfg = model_config(cfg, data.schema)
    model = GridModel(mcfg)
    if cfg.reach_weight and not mcfg.flood_steps:
        raise InputError("reach_weight needs the flood channels ([model] flood_steps > 0)")
    rollout = Rollout(model, cfg.focal_gamma, cfg.reach_weight > 0)
    net: nn.Module = nn.parallel.DistributedDataParallel(rollout) if world > 1 else rollout
    opt, sched, steps_per_epoch = optimiser(model, cfg, len(train_rows), world)

    if cfg.init_checkpoint:  # fine-tuning: weights only, a fresh optimiser and schedule
        _load_weights(model, cfg.init_checkpoint, data.schema, cfg.dataset)

    # --- resume from the last checkpoint of this run
    start_epoch, history, best, elapsed = 0, [], -1.0, 0.0
    if resume and last.exists():
        ckpt = _load_weights(model, last, data.schema, cfg.dataset)
        check_training_options(ckpt, str(last))
        start_epoch, history, best, elapsed = restore_run(ckpt, opt, sched)
    if rank == 0:
        print(
            f"{cfg.name}: {len(train_rows)} train / {len(val_rows)} val trajectories"
            f" (loaded in {time.perf_counter() - t0:.1f} s), {world} process(es),"
            f" {sum(p.numel() for p in model.parameters())} parameters,"
            f" epochs {start_epoch}..{cfg.epochs}",
            file=sys.stderr,
        )

    # --- epochs
    end = cfg.epochs if stop_after is None else min(cfg.epochs, start_epoch + stop_after)

    def batch(rows: np.ndarray, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        b = make_batch(data, rows, rng, cfg.max_suffix, cfg.dense_actions, choices=choices)
        return to_tensors(b)

    for epoch in range(start_epoch, end):
        loss, seconds = train_epoch(
            net, list(model.parameters()), opt, sched, cfg, train_rows, epoch, steps_per_epoch,
            batch, lambda out: combine(out, cfg), rank, world,
        )  # fmt: skip
        elapsed += seconds
        val = evaluate(rollout, data, val_rows, cfg, rank, world)
        record = {"epoch": epoch + 1, "train_loss": loss, "seconds": elapsed, **val}
        history.append(record)
        if rank == 0:
            print(
                f"epoch {epoch + 1}: train {record['train_loss']:.4f} val {val['val_loss']:.4f}"
                f" latent {val['val_latent']:.4f} reach {val['val_reach']:.4f} f1 {val['f1']:.4f}"
                f" f1_dense {val['f1_dense']:.4f}"
                f" ({elapsed:.0f} s)",
                file=sys.stderr,
            )
            best = save_run(
                run_dir, "grid", val["f1_dense"], best, model=model, opt=opt, sched=sched,
                epoch=epoch + 1, model_config=mcfg.to_json(), schema=data.schema.to_json(),
                config=cfg.to_json(), data=data_info, history=history, train_seconds=elapsed,
                world_size=world,
            )  # fmt: skip
        if world > 1:
            dist.barrier()
    return model, last


def _load_weights(model: GridModel, path: str | Path, schema: Any, dataset: str) -> dict[str, Any]:
    """Load ``path``'s weights into ``model`` after checking architecture, vocabulary and keys;
    returns the checkpoint (resume also restores its optimiser and schedule)."""
    ckpt = load_checkpoint(path)
    expected = model.cfg.to_json()
    if read_model_config(ckpt["model_config"], str(path)).to_json() != expected:
        raise CheckpointError(
            f"{path} is from another architecture: expected {expected},"
            f" found {ckpt['model_config']}"
        )
    check_vocabulary(schema, ckpt["schema"]["vocabulary"], dataset)
    check_state_dict(model, ckpt["model"], str(path))
    model.load_state_dict(ckpt["model"])
    return ckpt


def _extra_info(path: str, schema: Any) -> tuple[Any, dict[str, Any]]:
    """An extra dataset loaded under the main one's schema, and what the manifest records of it."""
    from parl.data.dataset import Dataset

    part = load_trajectories(path, schema=schema)
    with Dataset(path) as ds:
        collection = ds.config
    info = {
        "path": str(path),
        "hash": dataset_hash(path),
        "trajectories": len(part),
        "abstract_actions": int(len(part.actions)),
        "infeasible_actions": int((~part.feasible).sum()),
        "collection": collection,
    }
    return part, info


def main(argv: list[str] | None = None) -> None:
    """``python -m parl.training.train CONFIG [--resume] [--dataset=D] [--out-dir=O]
    [--epochs=N] [--dump-params]`` (what torchrun runs); ``--dump-params`` writes each rank's
    final parameters to ``<run dir>/params-rank<r>.pt``."""
    from parl.training.loop import dump_parameters, worker_arguments

    args = sys.argv[1:] if argv is None else argv
    cfg, options = worker_arguments(args, str(main.__doc__), TrainConfig)
    model, last = train_model(cfg, resume="resume" in options)
    if "dump-params" in options:
        dump_parameters(model, last.parent)
    if dist.is_initialized():
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
