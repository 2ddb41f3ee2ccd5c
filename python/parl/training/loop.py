"""The pieces of the epoch loop both trainers share (grid and object model): one epoch of clipped
Adam steps over this process's share of the shuffled trajectories, and restoring a run."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm


def train_epoch(
    net: nn.Module,
    params: list[torch.nn.Parameter],
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
    cfg: Any,
    train_rows: np.ndarray,
    epoch: int,
    steps: int,
    batch: Callable[[np.ndarray, np.random.Generator], dict[str, torch.Tensor]],
    loss_of: Callable[[dict[str, torch.Tensor]], torch.Tensor],
    rank: int = 0,
    world: int = 1,
) -> tuple[float, float]:
    """``steps`` steps over this rank's share of ``train_rows`` shuffled by ``(seed, epoch)``;
    ``batch(rows, rng)`` builds a step's inputs with the epoch's rank generator. Returns the last
    loss and the epoch's seconds."""
    t0 = time.perf_counter()
    B = cfg.batch_size
    order = np.random.default_rng([cfg.seed, epoch]).permutation(train_rows)
    mine = order[rank::world][: steps * B]
    rng = np.random.default_rng([cfg.seed, epoch, rank, 1])
    bar = tqdm(
        range(steps),
        desc=f"epoch {epoch + 1}/{cfg.epochs}",
        disable=not cfg.progress or rank != 0,
        leave=False,
    )
    loss = torch.zeros(())
    for step in bar:
        loss = loss_of(net(batch(mine[step * B : (step + 1) * B], rng)))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        opt.step()
        sched.step()
        if step % 10 == 0:
            bar.set_postfix(loss=f"{loss.item():.4f}", lr=f"{sched.get_last_lr()[0]:.2e}")
    return float(loss.item()), time.perf_counter() - t0


def restore_run(
    ckpt: dict[str, Any], opt: torch.optim.Optimizer, sched: Any, score: str = "f1_dense"
):
    """A checkpoint's optimiser and schedule restored; returns ``(start epoch, history, best
    ``score`` of its history, training seconds)``."""
    opt.load_state_dict(ckpt["optimizer"])
    sched.load_state_dict(ckpt["scheduler"])
    history = list(ckpt["history"])
    best = max([h[score] for h in history], default=-1.0)
    return int(ckpt["epoch"]), history, best, float(ckpt.get("train_seconds", 0.0))


def save_run(
    run_dir: Any,
    architecture: str,
    score: float,
    best: float,
    *,
    model: nn.Module,
    opt: torch.optim.Optimizer,
    sched: Any,
    epoch: int,
    **record: Any,
) -> float:
    """Write ``<run_dir>/last.pt`` with the weights, optimiser and schedule after ``epoch`` and
    ``record`` (model config, schema, config, data, history, ...), and ``best.pt`` too when
    ``score`` beats ``best``; returns the best score."""
    from parl.training.checkpoint import save_checkpoint

    state = {
        **record,
        "epoch": epoch,
        "model": model.state_dict(),
        "optimizer": opt.state_dict(),
        "scheduler": sched.state_dict(),
    }
    save_checkpoint(run_dir / "last.pt", state, architecture)
    if score > best:
        save_checkpoint(run_dir / "best.pt", state, architecture)
        return score
    return best


def start_process(cfg: Any) -> tuple[int, int]:
    """This process's ``(world, rank)`` (torchrun's environment; gloo DDP when several, NCCL
    for a ``device = "cuda"`` recipe), its torch threads, seed and deterministic algorithms;
    refuses a recipe without a dataset, or one for a GPU where torch sees none; makes the run
    directory."""
    import os

    import torch.distributed as dist

    from parl.errors import InputError

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    cuda = getattr(cfg, "device", "cpu") == "cuda"
    if cuda:
        if not torch.cuda.is_available():
            raise InputError("the recipe asks for device 'cuda', but torch sees no GPU")
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        # deterministic cuBLAS (torch.use_deterministic_algorithms needs it on a GPU)
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    torch.use_deterministic_algorithms(True)
    if not cfg.dataset:
        raise InputError("the training config names no dataset")
    cfg.run_dir.mkdir(parents=True, exist_ok=True)
    return world, rank


def optimiser(model: nn.Module, cfg: Any, train_rows: int, world: int):
    """Adam with linear warm-up then cosine decay over ``cfg.epochs``; returns ``(opt, sched,
    steps per epoch)`` (each of ``world`` processes takes ``cfg.batch_size`` rows a step)."""
    from parl.training.losses import lr_factor

    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = max(1, train_rows // (cfg.batch_size * world))
    total = cfg.epochs * steps
    warmup = max(1, int(cfg.warmup_epochs * steps))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, warmup, total, cfg.min_lr_ratio)
    )
    return opt, sched, steps


def worker_arguments(args: list[str], usage: str, cfg_class: Any) -> tuple[Any, dict[str, str]]:
    """What a trainer's ``python -m`` entry point (torchrun's worker) reads: ``CONFIG`` and the
    options ``--resume``, ``--dataset=D``, ``--out-dir=O``, ``--epochs=N``, ``--dump-params``;
    returns the config with those applied and the options."""
    from dataclasses import replace

    options = dict(a[2:].partition("=")[::2] for a in args if a.startswith("--"))
    paths = [a for a in args if not a.startswith("--")]
    if len(paths) != 1:
        raise SystemExit(usage)
    cfg = cfg_class.load(paths[0])
    if options.get("dataset"):
        cfg = replace(cfg, dataset=options["dataset"])
    if options.get("out-dir"):
        cfg = replace(cfg, out_dir=options["out-dir"])
    if options.get("epochs"):
        cfg = replace(cfg, epochs=int(options["epochs"]))
    return cfg, options


def dump_parameters(model: nn.Module, run_dir: Any) -> None:
    """Write this rank's parameters to ``<run dir>/params-rank<r>.pt`` (to check DDP agrees)."""
    import os

    torch.save(model.state_dict(), run_dir / f"params-rank{os.environ.get('RANK', '0')}.pt")
