"""An object-model checkpoint (the kitchen) -> a ``domain: kitchen`` bundle.

The parity check runs on the first observations of kitchen scenes never collected (seeds from
:data:`parl.training.export.PARITY_SEEDS`, rendered in PyBullet), in the checkpoint's setting and
split. The observation range is the env's: coordinates within ``±BOUND`` metres, colours in [0, 1].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from parl.training.objects import load_object_checkpoint, object_model_from_checkpoint


def held_out_scenes(setting: str, options: dict | None = None, count: int = 8):
    """Observations and object masks of the first states of ``count`` held-out scenes."""
    from parl.envs.kitchen import make
    from parl.training.export import PARITY_SEEDS

    opts = {k: v for k, v in (options or {}).items() if k != "setting" and v not in ([], None)}
    env = make(setting, **opts)
    try:
        obs = [env.reset(seed=s)[0] for s in list(PARITY_SEEDS)[:count]]
    finally:
        env.close()
    points = np.stack([o["points"] for o in obs]).astype(np.float32)
    masks = np.stack([o["object_mask"] for o in obs]).astype(bool)
    return points, masks


def export_object_checkpoint(checkpoint: str | Path, directory: str | Path) -> Path:
    """Write the bundle of an object-model ``checkpoint`` to ``directory`` (parity-checked)."""
    from parl.envs.kitchen.base import BOUND
    from parl.models.export import export_bundle
    from parl.training.export import training_record

    ckpt = load_object_checkpoint(checkpoint)
    model, schema = object_model_from_checkpoint(ckpt, str(checkpoint))
    collection = ckpt.get("data", {}).get("collection", {})
    options = dict(collection.get("options") or {})
    setting = options.pop("setting", collection.get("setting", "all-objects"))
    options.pop("withhold", None)  # parity scenes may show any combination
    points, masks = held_out_scenes(setting, options)
    return export_bundle(
        directory,
        encoder=model.encoder,
        feasibility=model.feasibility,
        transition=model.transition,
        schema=schema,
        observation_shape=tuple(points.shape[1:]),
        example_observations=points,
        example_masks=masks,
        num_objects=int(points.shape[1]),
        domain="kitchen",
        training=training_record(ckpt, checkpoint, "objects"),
        data=ckpt.get("data"),
        observation_range=(-BOUND, BOUND),
    )
