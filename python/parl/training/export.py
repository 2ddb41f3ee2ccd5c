"""``parl export CHECKPOINT DIR``: a trained grid-model checkpoint -> a parl bundle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from parl.errors import InputError
from parl.training.checkpoint import load_checkpoint, model_from_checkpoint

#: Seeds of the held-out scenes the ONNX-vs-torch parity check runs on (collection uses 0..N).
PARITY_SEEDS = range(10**6, 10**6 + 8)


def held_out_observations(setting: str, options: dict | None = None) -> np.ndarray:
    """Initial observations of scenes never collected (seeds from :data:`PARITY_SEEDS`)."""
    from parl.envs.babyai import make

    opts = {k: v for k, v in (options or {}).items() if k != "setting" and v not in ([], None)}
    env = make(setting, **opts)
    return np.stack([env.reset(seed=s)[0] for s in PARITY_SEEDS]).astype(np.float32)


def export_checkpoint(
    checkpoint: str | Path,
    directory: str | Path,
    snap_content: bool = False,
    snap_margin: float = 1.0,
) -> Path:
    """Write the bundle of ``checkpoint`` to ``directory`` (parity-checked) and return it.

    ``snap_content`` exports the transition with each rolled cell's content snapped to the
    nearest embedding of a real cell (:meth:`parl.models.grid.GridTransition.snap_content`),
    where it is closer than ``snap_margin`` times the runner-up.
    """
    from parl.envs.babyai import OBS_SHAPE
    from parl.envs.babyai.observation import cell_values
    from parl.models.export import export_bundle

    ckpt = load_checkpoint(checkpoint)
    model, schema = model_from_checkpoint(ckpt, str(checkpoint))
    model.eval()
    if snap_content:
        try:
            cells = torch.as_tensor(cell_values())
            model.transition.snap_content(model.encoder, cells, snap_margin)
        except ValueError as exc:
            raise InputError(f"{checkpoint}: cannot snap content: {exc}") from exc
    collection = ckpt.get("data", {}).get("collection", {})
    setting = collection.get("setting", "key-door")
    observations = held_out_observations(setting, collection.get("options"))
    last = ckpt["history"][-1] if ckpt.get("history") else {}
    training = {
        "architecture": "grid",
        "checkpoint": str(checkpoint),
        "epoch": ckpt.get("epoch"),
        "train_seconds": ckpt.get("train_seconds"),
        "world_size": ckpt.get("world_size"),
        "model_config": ckpt["model_config"],
        "config": ckpt.get("config"),
        "validation": last,
        "snap_content": snap_content,
        "snap_margin": snap_margin if snap_content else None,
    }
    return export_bundle(
        directory,
        encoder=model.encoder,
        feasibility=model.feasibility,
        transition=model.transition,
        schema=schema,
        observation_shape=tuple(OBS_SHAPE),
        example_observations=observations,
        domain="babyai",
        training=training,
        data=ckpt.get("data"),
    )
