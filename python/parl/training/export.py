"""``parl export CHECKPOINT DIR``: a trained checkpoint -> a parl bundle.

A grid-model checkpoint takes its export settings from the recipe's ``[export]`` table (recorded in
the checkpoint) unless the call overrides them; an object-model checkpoint (the kitchen) has none.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from parl.errors import InputError
from parl.training.checkpoint import (
    checkpoint_architecture,
    load_checkpoint,
    model_from_checkpoint,
)

#: Seeds of the held-out scenes the ONNX-vs-torch parity check runs on (collection uses 0..N).
PARITY_SEEDS = range(10**6, 10**6 + 8)


def held_out_observations(setting: str, options: dict | None = None) -> np.ndarray:
    """Initial observations of scenes never collected (seeds from :data:`PARITY_SEEDS`)."""
    from parl.envs.babyai import make

    opts = {k: v for k, v in (options or {}).items() if k != "setting" and v not in ([], None)}
    env = make(setting, **opts)
    return np.stack([env.reset(seed=s)[0] for s in PARITY_SEEDS]).astype(np.float32)


def held_out_for(data: dict | None) -> np.ndarray:
    """:func:`held_out_observations` of the setting and options a manifest's or checkpoint's
    ``data`` record was collected with (Key-Door where it names none)."""
    collection = (data or {}).get("collection", {})
    return held_out_observations(collection.get("setting", "key-door"), collection.get("options"))


def snap_margin_for(
    ckpt: dict[str, Any], snap: bool | None, margin: float | None, where: str
) -> float | None:
    """The snapping margin to export with, ``None`` for no snapping.

    ``snap`` ``None`` follows ``margin`` if given, else the recipe's ``[export] snap_margin``;
    ``True`` requires one of them; ``False`` turns snapping off (and refuses a margin).
    """
    if snap is False:
        if margin is not None:
            raise InputError(f"{where}: a snap margin was given with snapping turned off")
        return None
    recorded = (ckpt.get("config") or {}).get("export") or {}
    margin = recorded.get("snap_margin") if margin is None else margin
    if snap and margin is None:
        raise InputError(
            f"{where}: snapping needs a margin in (0, 1): give one (--snap-margin M), or set"
            " snap_margin in the recipe's [export] table"
        )
    return margin


def training_record(ckpt: dict[str, Any], checkpoint: str | Path, architecture: str):
    """What a bundle's manifest records of the training run behind it (``training``)."""
    return {
        "architecture": architecture,
        "checkpoint": str(checkpoint),
        "epoch": ckpt.get("epoch"),
        "train_seconds": ckpt.get("train_seconds"),
        "world_size": ckpt.get("world_size"),
        "model_config": ckpt["model_config"],
        "config": ckpt.get("config"),
        "validation": ckpt["history"][-1] if ckpt.get("history") else {},
    }


def export_checkpoint(
    checkpoint: str | Path,
    directory: str | Path,
    snap: bool | None = None,
    snap_margin: float | None = None,
) -> Path:
    """Write the bundle of ``checkpoint`` to ``directory`` (parity-checked) and return it.

    With a snapping margin (see :func:`snap_margin_for`) the transition is exported with each
    rolled cell's content snapped to the nearest embedding of a real cell where that is closer
    than the margin times the runner-up
    (:meth:`parl.models.grid.GridTransition.snap_content`).
    """
    from parl.envs.babyai import OBS_SHAPE
    from parl.envs.babyai.observation import cell_values
    from parl.models.export import export_bundle
    from parl.models.grid import CHANNEL_SIZES

    if checkpoint_architecture(checkpoint) == "objects":
        if snap or snap_margin is not None:
            raise InputError(f"{checkpoint}: snapping is for grid models, not the object model")
        from parl.training.objects_export import export_object_checkpoint

        return export_object_checkpoint(checkpoint, directory)
    ckpt = load_checkpoint(checkpoint)
    model, schema = model_from_checkpoint(ckpt, str(checkpoint))
    model.eval()
    margin = snap_margin_for(ckpt, snap, snap_margin, str(checkpoint))
    if margin is not None:
        try:
            cells = torch.as_tensor(cell_values())
            model.transition.snap_content(model.encoder, cells, margin)
        except ValueError as exc:
            raise InputError(f"{checkpoint}: cannot snap content: {exc}") from exc
    observations = held_out_for(ckpt.get("data"))
    training = {
        **training_record(ckpt, checkpoint, "grid"),
        "snap_content": margin is not None,
        "snap_margin": margin,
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
        # Observation values are indices into the encoder's tables (type, colour, state, ...).
        observation_range=(0.0, float(max(CHANNEL_SIZES) - 1)),
    )
