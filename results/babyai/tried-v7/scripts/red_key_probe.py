"""Red key: (pick-up red key) on the true states and on the latent rolled along the true plan.

Usage: ``python red_key_probe.py CHECKPOINT [N_TASKS]`` (validation seeds from 1,100,000). For
each step of the true plan: the model's probability of (pick-up red key) from phi of the true
state and from the rolled latent, the actions rated above 0.9 that are infeasible (true state,
rolled latent), and the reach ("can face") channel at the red key's cell (rolled, true-state).
"""

from __future__ import annotations

import sys

import numpy as np
import torch
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

from parl.envs.babyai import execute, shortest_plan
from parl.eval.tasks import eval_setting
from parl.training.checkpoint import load_checkpoint, model_from_checkpoint
from parl.training.labels import action_codes, feasibility_labels


def main(path: str, tasks: int) -> None:
    torch.set_num_threads(1)
    model, schema = model_from_checkpoint(load_checkpoint(path), path)
    model.eval()
    names = [str(a) for a in schema.actions]
    table = torch.as_tensor(np.asarray(schema.token_table))
    codes = action_codes(schema)
    red_key = names.index("(pick-up red key)")
    setting = eval_setting("all-objects-red-key")

    def encode(obs: np.ndarray) -> torch.Tensor:
        return model.encoder(torch.as_tensor(obs[None].astype(np.float32)))

    def false_positives(z: torch.Tensor, true: np.ndarray) -> list[str]:
        p = model.feasibility(z.expand(len(names), -1, -1, -1), table).numpy()
        return [names[i] for i in np.where((p > 0.9) & ~true)[0]]

    for seed in range(1_100_000, 1_100_000 + tasks):
        env = setting.make_env()
        obs, _ = env.reset(seed=seed)
        plan = shortest_plan(env)
        print(seed, "plan of", len(plan))
        with torch.no_grad():
            z = encode(obs)
            for action in plan:
                true, zt = feasibility_labels(obs, codes), encode(obs)
                r, c = np.argwhere(
                    (obs[..., 0] == OBJECT_TO_IDX["key"]) & (obs[..., 1] == COLOR_TO_IDX["red"])
                )[0]
                p_true = float(model.feasibility(zt, table[red_key][None]))
                p_roll = float(model.feasibility(z, table[red_key][None]))
                reach_roll, reach_true = float(z[0, r, c, -1]), float(zt[0, r, c, -1])
                print(
                    f"  {'feasible  ' if true[red_key] else 'infeasible'}"
                    f" p true {p_true:.3f} rolled {p_roll:.3f}"
                    f" | reach at key rolled {reach_roll:.2f} true {reach_true:.2f}"
                    f" | fp true {false_positives(zt, true)} rolled {false_positives(z, true)}"
                    f" | next {action}"
                )
                index = names.index(str(action))
                z = model.transition(z, table[index][None])
                execute(env, action)
                obs = env.gen_obs()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 12)
