"""Red key: the transition's own flood gates along the true plan (a model without content channels).

Usage: ``python red_key_gate_probe.py CHECKPOINT``. For the first three actions of the true plan of
three validation tasks: the start gate at the red key's cell (and the largest elsewhere, which is
the agent's), and the passability of the locked doors, as T's flood reads them from its output.
"""

from __future__ import annotations

import sys

import numpy as np
import torch
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

from parl.envs.babyai import execute, shortest_plan
from parl.eval.tasks import eval_setting
from parl.models.grid import GridModel
from parl.training.checkpoint import load_checkpoint, model_from_checkpoint


def features(model: GridModel, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """T's output before its flood (the blocks of :class:`GridTransition`, full-latent kind)."""
    t = model.transition
    words, y = t.words(action), latent.permute(0, 3, 1, 2)
    for i, (a, film, b) in enumerate(zip(t.a, t.film, t.b, strict=True)):
        gamma, beta = film(words[:, i])[:, :, None, None].chunk(2, dim=1)
        y = y + b(torch.relu(a(torch.relu(y)) * (1 + gamma) + beta))
    return y


def main(path: str) -> None:
    torch.set_num_threads(1)
    model, schema = model_from_checkpoint(load_checkpoint(path), path)
    model.eval()
    names = [str(a) for a in schema.actions]
    table = torch.as_tensor(np.asarray(schema.token_table))
    for seed in (1_100_000, 1_100_002, 1_100_011):
        env = eval_setting("all-objects-red-key").make_env()
        obs, _ = env.reset(seed=seed)
        with torch.no_grad():
            z = model.encoder(torch.as_tensor(obs[None].astype(np.float32)))
            for action in shortest_plan(env)[:3]:
                token = table[names.index(str(action))][None]
                gates = torch.sigmoid(model.transition.flood.gates(features(model, z, token)))[0]
                z = model.transition(z, token)
                execute(env, action)
                obs = env.gen_obs()
                key = (obs[..., 0] == OBJECT_TO_IDX["key"]) & (obs[..., 1] == COLOR_TO_IDX["red"])
                locked = (obs[..., 0] == OBJECT_TO_IDX["door"]) & (obs[..., 2] == 2)
                start, passable = gates[1].numpy(), gates[0].numpy()
                print(
                    seed,
                    action,
                    f"start gate at red key {float(start[key][0]):.2f},"
                    f" elsewhere at most {float(start[~key].max()):.2f};"
                    f" passable at locked doors {np.round(passable[locked], 2).tolist()}",
                )


if __name__ == "__main__":
    main(sys.argv[1])
