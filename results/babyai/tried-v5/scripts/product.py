"""Experiment: reference beam search with product scoring instead of min, closed loop on
validation."""

import json
import sys
import time

import numpy as np

sys.path.insert(0, "python")
import parl.eval.tasks as T
import parl.planning.reference as R
from parl.bundle import load_bundle
from parl.eval.closed_loop import run_episode
from parl.eval.planners import Proposal
from parl.eval.tasks import *  # noqa
from parl.planning.onnx_model import OnnxModel

src = (
    open(R.__file__)
    .read()
    .replace("score = min(beam[b][0], f)", "score = np.float32(beam[b][0] * f)")
)
ns = {}
exec(compile(src, "ref_product", "exec"), ns)
plan_fn = ns["reference_plan"] if sys.argv[3] == "product" else R.reference_plan

bundle_path, setting, mode, thr, beam, ntasks = (
    sys.argv[1],
    sys.argv[2],
    sys.argv[3],
    float(sys.argv[4]),
    int(sys.argv[5]),
    int(sys.argv[6]),
)
bundle = load_bundle(bundle_path, check_graphs=False)
model = OnnxModel(bundle, threads=1)
schema = bundle.schema
table = np.asarray(schema.token_table, np.int64)


class Src:
    def __init__(self):
        self.schema = schema

    def propose(self, env, obs, goal, exclude):
        t = time.perf_counter()
        latent = model.encode(np.asarray(obs, np.float32)[None])[0]
        idx = schema.action_index
        r = plan_fn(
            model.feasibility,
            model.transition,
            table,
            latent,
            schema.goal_mask(goal),
            exclude=tuple(idx[a] for a in exclude),
            beam_width=beam,
            horizon=8,
            max_batch=256,
            accept_threshold=thr,
        )
        acts = tuple(schema.actions[i] for i in r.actions)
        return Proposal(acts, tuple(r.scores), r.score, r.score >= thr, time.perf_counter() - t)


env = T.eval_setting(setting).make_env()
succ = 0
t0 = time.time()
for i, seed in enumerate(T.task_seeds(ntasks, 1_100_000)):
    ep = run_episode(env, seed, Src())
    succ += ep.success
    print(i, seed, ep.success, ep.failure, len(ep.trace), f"{time.time() - t0:.0f}s", flush=True)
print(
    json.dumps(
        {
            "bundle": bundle_path,
            "mode": mode,
            "thr": thr,
            "beam": beam,
            "tasks": ntasks,
            "success": succ / ntasks,
        }
    )
)
