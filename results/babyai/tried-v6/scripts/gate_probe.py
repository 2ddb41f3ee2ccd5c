import sys

import numpy as np
import torch

sys.path.insert(0, "python")
from parl.actions import ActionSchema
from parl.envs.babyai import execute, make, shortest_plan, split_options
from parl.models.grid import GridModel, GridModelConfig
from parl.training.checkpoint import load_checkpoint

ck = load_checkpoint(sys.argv[1])
m = GridModel(GridModelConfig(**ck["model_config"]))
m.load_state_dict(ck["model"])
m.eval()
schema = ActionSchema.from_json(ck["schema"])
env = make("two-corridors", **split_options("longer-steps", "test"))
u = env.unwrapped


def gates(flood, h):
    g = torch.sigmoid(flood.gates(h))
    return g[:, 0], g[:, 1]


for seed in range(1100000, 1100006):
    env.reset(seed=seed)
    plan = shortest_plan(u)
    with torch.no_grad():
        z = m.encoder(torch.as_tensor(u.last_obs[None].astype(np.float32)))
        out = []
        for i, a in enumerate(plan):
            obs_before = u.last_obs.copy()
            tok = torch.as_tensor([schema.tokens(a)])
            # replicate transition to get x before flood
            T = m.transition
            words = T.words(tok)
            x = z.permute(0, 3, 1, 2)
            for j, (ca, film, cb) in enumerate(zip(T.a, T.film, T.b, strict=True)):
                gam, bet = film(words[:, j])[:, :, None, None].chunk(2, dim=1)
                x = x + cb(torch.relu(ca(torch.relu(x)) * (1 + gam) + bet))
            pas, start = gates(T.flood, x)
            z = T(z, tok)
            execute(env, a)
            if str(a).startswith("(open"):
                # door cell: find cell that changed to open door of that colour
                obs = u.last_obs
                diff = np.argwhere((obs_before[:, :, 2] != obs[:, :, 2]) & (obs[:, :, 0] == 4))
                for xx, yy in diff:
                    # true encoder gate for comparison
                    h = m.encoder
                    idx = torch.as_tensor(obs[None].astype(np.int64))
                    e = sum(
                        t(idx[..., k].clamp(0, t.num_embeddings - 1))
                        for k, t in enumerate(h.tables)
                    ).permute(0, 3, 1, 2)
                    ptrue, _ = gates(h.flood, e)
                    out.append(
                        f"{i}:{a} door({xx},{yy}) rolled pass {pas[0, xx, yy]:.2f} "
                        f"true-enc pass {ptrue[0, xx, yy]:.2f} reach {z[0, xx, yy, -2]:.2f}"
                    )
    print(seed)
    print("   " + "\n   ".join(out))
