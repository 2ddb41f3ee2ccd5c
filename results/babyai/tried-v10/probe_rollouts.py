"""Two-Corridors: where the rolled latent goes wrong along the true plan (see README.md here).

For the first N validation tasks, the symbolic planner's plan is executed with the oracle
controller while the checkpoint's transition rolls it from phi(s_0). Per plan position: how many
true steps the model rates below 0.9, and the flood's facing channel at the acted-on object
(rolled and phi); per door opened: its passability (rolled and phi). ``--margin M`` snaps the
rolled content as ``parl export --snap-content --snap-margin M`` does.

    python results/babyai/tried-v10/probe_rollouts.py CHECKPOINT [--margin 0.6]
"""

import argparse
from collections import defaultdict

import numpy as np
import torch

from parl.envs.babyai import goal_action, observe, shortest_plan
from parl.envs.babyai.controller import _concepts, _find, execute
from parl.envs.babyai.observation import cell_values
from parl.eval.sweep import VALIDATION_SEED
from parl.eval.tasks import eval_setting
from parl.training.checkpoint import load_checkpoint, model_from_checkpoint

parser = argparse.ArgumentParser()
parser.add_argument("checkpoint")
parser.add_argument("--tasks", type=int, default=40)
parser.add_argument("--margin", type=float, default=None)
args = parser.parse_args()

model, schema = model_from_checkpoint(load_checkpoint(args.checkpoint))
model.eval()
if args.margin is not None:
    model.transition.snap_content(model.encoder, torch.as_tensor(cell_values()), args.margin)
table = np.asarray(schema.token_table, np.int64)
env = eval_setting("two-corridors").make_env()
k = model.cfg.content_channels


def encode(u) -> torch.Tensor:
    return model.encoder(torch.as_tensor(observe(u), dtype=torch.float32)[None])


def passable(z: torch.Tensor) -> torch.Tensor:
    return torch.sigmoid(model.encoder.flood.gates(z[..., :k].permute(0, 3, 1, 2)))[0, 0]


steps, doors = defaultdict(list), defaultdict(list)
with torch.no_grad():
    for seed in range(VALIDATION_SEED, VALIDATION_SEED + args.tasks):
        env.reset(seed=seed)
        u = env.unwrapped
        z, opened = encode(u), 0
        for i, action in enumerate(shortest_plan(u, goal_action(u))):
            tokens = torch.as_tensor(table[[schema.action_index[action]]])
            phi = encode(u)
            x, y = _find(u, *_concepts(action))[0][1]
            score = float(model.feasibility(z, tokens)[0])
            steps[i].append((score, float(z[0, x, y, -1]), float(phi[0, x, y, -1])))
            z = model.transition(z, tokens)
            if not execute(env, action).success:
                break
            if action.verb == "open":
                opened += 1
                door = _find(u, _concepts(action)[0], "door")[0][1]
                doors[opened].append((float(passable(z)[door]), float(passable(encode(u))[door])))

print("position | true steps rated < 0.9 | face at the object: rolled / phi (mean)")
for i, rows in sorted(steps.items()):
    r = np.array(rows)
    low = int((r[:, 0] < 0.9).sum())
    print(f"{i} | {low}/{len(r)} | {r[:, 1].mean():.3f} / {r[:, 2].mean():.3f}")
print("door opened | passability rolled: min / p10 / median | phi: min / median")
for n, rows in sorted(doors.items()):
    r = np.array(rows)
    print(
        f"#{n} ({len(r)}) | {r[:, 0].min():.3f} / {np.percentile(r[:, 0], 10):.3f} /"
        f" {np.median(r[:, 0]):.3f} | {r[:, 1].min():.3f} / {np.median(r[:, 1]):.3f}"
    )
