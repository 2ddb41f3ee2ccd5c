"""A GIF of the symbolic planner's plan executed in a kitchen (the env's RGB pictures).

    python benchmarks/kitchen_gif.py sink --seed 3 --out runs/kitchen-sink-3.gif

Prints the mission, the plan and each step's outcome as JSON.
"""

from __future__ import annotations

import argparse
import json

import imageio.v2 as imageio

from parl.envs.kitchen import SCHEMA, make


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("setting", choices=["all-objects", "sink"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="kitchen.gif")
    ap.add_argument("--longest", type=int, default=0, help="try seeds until a plan this long")
    args = ap.parse_args()
    env = make(args.setting, render_mode="rgb_array", decor=True, width=64, height=48)
    seed = args.seed
    _, info = env.reset(seed=seed)
    while len(env.plan) < args.longest:
        seed += 1
        _, info = env.reset(seed=seed)
    frames, steps = [env.render()], []
    for action in env.plan:
        _, reward, done, _, step = env.step(SCHEMA.action_index[action])
        frames.append(env.render())
        steps.append({"action": step["action"], "feasible": step["feasible"], "reward": reward})
    imageio.mimsave(args.out, frames, duration=1.0, loop=0)
    print(json.dumps({"seed": seed, "mission": info["mission"], "steps": steps, "gif": args.out}))
    env.close()


if __name__ == "__main__":
    main()
