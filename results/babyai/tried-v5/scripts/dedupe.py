"""Experiment: reference beam search + dedupe of beam nodes by binarized feasibility profile
(closed set)."""

import json
import sys
import time

import numpy as np

sys.path.insert(0, "python")
import parl.eval.tasks as T
from parl.bundle import load_bundle
from parl.eval.closed_loop import run_episode
from parl.eval.planners import Proposal
from parl.planning.onnx_model import OnnxModel
from parl.planning.reference import ReferenceResult, _chunked


def plan_dedupe(
    feasibility,
    transition,
    token_table,
    latent,
    goal,
    *,
    exclude=(),
    beam_width=16,
    horizon=8,
    max_batch=256,
    accept_threshold=0.5,
    closed_set=True,
):
    A = len(token_table)
    beam = [(np.float32(1.0), [], [], latent)]
    finished = []
    closed = {}
    ev = tr = 0
    for depth in range(1, horizon + 1):
        pairs = [(b, a) for b in range(len(beam)) for a in range(A)]
        latents = np.stack([beam[b][3] for b, _ in pairs]).astype(np.float32)
        actions = token_table[[a for _, a in pairs]]
        feas = _chunked(feasibility, latents, actions, None, max_batch).reshape(len(beam), A)
        ev += len(pairs)
        keep = []
        for b, node in enumerate(beam):
            key = (feas[b] > 0.5).tobytes()
            if key in closed and closed[key] >= node[0]:
                continue
            closed[key] = node[0] if closed_set else -1.0
            keep.append(b)
        last = depth == horizon
        cand = [(b, a) for b in keep for a in range(A) if depth > 1 or a not in exclude]
        if not cand:
            break
        children = []
        for p, (b, a) in enumerate(cand):
            f = np.float32(feas[b, a])
            score = min(beam[b][0], f)
            pa, ps = beam[b][1] + [a], beam[b][2] + [float(f)]
            if goal[a]:
                if score > 0:
                    finished.append((score, pa, ps))
            else:
                children.append((score, p, pa, ps, b, a))
        children.sort(key=lambda c: (-c[0], c[1]))
        children = children[:beam_width]
        accepted = any(s >= accept_threshold for s, _, _ in finished)
        best = max([s for s, _, _ in finished], default=np.float32(0.0))
        if last or not children or accepted or children[0][0] <= best:
            break
        lat = np.stack([beam[c[4]][3] for c in children]).astype(np.float32)
        nexts = _chunked(transition, lat, token_table[[c[5] for c in children]], None, max_batch)
        tr += len(children)
        beam = [(c[0], c[2], c[3], nexts[i]) for i, c in enumerate(children)]
    if not finished:
        return ReferenceResult([], [], 0.0, ev, tr)
    acc = [f for f in finished if f[0] >= accept_threshold]
    bp = (
        min(acc, key=lambda f: (len(f[1]), -f[0]))
        if acc
        else min(finished, key=lambda f: (-f[0], len(f[1])))
    )
    return ReferenceResult(bp[1], bp[2], float(bp[0]), ev, tr)


bundle_path, setting, thr, beam, ntasks = (
    sys.argv[1],
    sys.argv[2],
    float(sys.argv[3]),
    int(sys.argv[4]),
    int(sys.argv[5]),
)
bundle = load_bundle(bundle_path, check_graphs=False)
model = OnnxModel(bundle, threads=1)
schema = bundle.schema
table = np.asarray(schema.token_table, np.int64)
times = []


class Src:
    def __init__(self):
        self.schema = schema

    def propose(self, env, obs, goal, exclude):
        t = time.perf_counter()
        latent = model.encode(np.asarray(obs, np.float32)[None])[0]
        idx = schema.action_index
        r = plan_dedupe(
            model.feasibility,
            model.transition,
            table,
            latent,
            schema.goal_mask(goal),
            exclude=tuple(idx[a] for a in exclude),
            beam_width=beam,
            accept_threshold=thr,
        )
        times.append(time.perf_counter() - t)
        acts = tuple(schema.actions[i] for i in r.actions)
        return Proposal(acts, tuple(r.scores), r.score, r.score >= thr, times[-1])


env = T.eval_setting(setting).make_env()
succ = 0
t0 = time.time()
fails = {}
for i, seed in enumerate(T.task_seeds(ntasks, 1_100_000)):
    ep = run_episode(env, seed, Src())
    succ += ep.success
    fails[ep.failure] = fails.get(ep.failure, 0) + 1
    print(i, seed, ep.success, ep.failure, len(ep.trace), f"{time.time() - t0:.0f}s", flush=True)
print(
    json.dumps(
        {
            "bundle": bundle_path,
            "setting": setting,
            "thr": thr,
            "beam": beam,
            "tasks": ntasks,
            "success": succ / ntasks,
            "failures": fails,
            "median_s": float(np.median(times)),
        }
    )
)
