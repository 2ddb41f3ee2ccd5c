import sys

import numpy as np

sys.path.insert(0, "python")
from parl.bundle import load_bundle
from parl.envs.babyai import execute, make, shortest_plan, split_options
from parl.planning.onnx_model import OnnxModel
from parl.training.labels import reachability

b = sys.argv[1]
model = OnnxModel(load_bundle(b))
schema = load_bundle(b).schema
env = make("two-corridors", **split_options("longer-steps", "test"))
u = env.unwrapped
res = []
for seed in range(1100000, 1100012):
    env.reset(seed=seed)
    plan = shortest_plan(u)
    z = model.encode(u.last_obs.astype(np.float32)[None])
    row = []
    for _, a in enumerate(plan):
        tok = np.asarray([schema.tokens(a)], np.int64)
        z = model.transition(z, tok)
        execute(env, a)
        walk, face = reachability(u.last_obs)
        pred = z[0, :, :, -2] > 0.5
        fp = int((pred & ~walk).sum())
        fn = int((~pred & walk).sum())
        row.append(f"{a} fp{fp} fn{fn}")
    print(seed, " | ".join(row))
