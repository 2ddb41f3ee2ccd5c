"""DAgger rounds for the low-level policy: the oracle labels the states the policy visits.

Behaviour cloning alone sees only the controller's own states; one wrong turn of the policy leads
it where no demonstration went, and it loops there until it gives up. A DAgger round rolls the
current policy out on training tasks of the dataset's setting and split (seeds from
:data:`DAGGER_SEED`, disjoint from collection, validation and test seeds), and labels every state
it visits with what the oracle controller would do next for the same abstract action
(:func:`expert_action`); those samples join the training set. Supervision: the demonstrator queried
at new states, declared as (b) (simulator-queried) in the policy's manifest.

Along each task's symbolic plan, every action is rolled out by the policy on a copy of the env,
and the oracle then executes it on the original, so the next action starts from a state the
plan reaches.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from parl.actions import AbstractAction
from parl.policies.film import FiLMPolicy
from parl.policies.samples import DONE, Samples

#: First task seed of DAgger round 0 (round r starts at DAGGER_SEED + r * tasks per round).
DAGGER_SEED = 500_000


def expert_action(env: Any, action: AbstractAction, before: tuple) -> int:
    """The oracle controller's next primitive action for ``action`` in ``env``'s state; ``done``
    once the action is achieved (against the :func:`parl.envs.babyai.snapshot` ``before`` it
    started from) or when the controller would not move at all."""
    from parl.envs.babyai import achieved, execute

    if achieved(env.unwrapped, action, before):
        return DONE
    trial = copy.deepcopy(env)
    result = execute(trial, action)
    return int(result.actions[0]) if result.actions else DONE


@torch.no_grad()
def dagger_samples(
    model: FiLMPolicy,
    setting: str,
    options: dict[str, Any],
    seeds: list[int],
    kinds: list[str],
    max_steps: int,
    progress: bool = False,
) -> Samples:
    """Samples of the states ``model`` visits on the tasks of ``seeds``, labelled by the oracle."""
    from parl.envs.babyai import SCHEMA, execute, make, shortest_plan, snapshot

    model.eval()
    env = make(setting, **options)
    obs, tokens, targets, traj, kind = [], [], [], [], []
    for seed in tqdm(seeds, desc="DAgger rollouts", unit="task", disable=not progress, leave=False):
        env.reset(seed=seed)
        for action in shortest_plan(env.unwrapped) or []:
            tok = np.asarray(SCHEMA.tokens(action), np.int64)
            trial = copy.deepcopy(env)
            u = trial.unwrapped
            before = snapshot(u)
            for _ in range(max_steps):
                label = expert_action(trial, action, before)
                obs.append(u.last_obs.copy())
                tokens.append(tok)
                targets.append(label)
                traj.append(seed)
                kind.append(kinds.index(action.verb))
                logits = model(torch.as_tensor(u.last_obs[None]), torch.as_tensor(tok[None]))
                step = int(logits.argmax(1))
                if step == DONE:
                    break
                _, _, terminated, truncated, _ = trial.step(step)
                if terminated or truncated:
                    break
            result = execute(env, action)
            if not result.success or result.terminated or result.truncated:
                break
    model.train()
    return Samples(
        np.stack(obs) if obs else np.zeros((0, 13, 13, 5), np.uint8),
        np.stack(tokens) if tokens else np.zeros((0, SCHEMA.max_tokens), np.int64),
        np.asarray(targets, np.int64),
        np.asarray(traj, np.int64),
        np.asarray(kind, np.int64),
        kinds,
        list(SCHEMA.vocabulary),
        7,
        {"setting": setting, "options": options, "seeds": [seeds[0], seeds[-1]] if seeds else []},
    )


def concat_samples(first: Samples, rest: list[Samples]) -> Samples:
    """``first`` followed by ``rest`` (trajectory ids of ``rest`` offset to stay distinct)."""
    parts = [first, *rest]
    offset, trajs = 0, []
    for p in parts:
        trajs.append(p.trajectory + offset)
        offset += int(p.trajectory.max()) + 1 if len(p) else 0
    return Samples(
        np.concatenate([p.observations for p in parts]),
        np.concatenate([p.tokens for p in parts]),
        np.concatenate([p.targets for p in parts]),
        np.concatenate(trajs),
        np.concatenate([p.kind for p in parts]),
        first.kinds,
        first.vocabulary,
        first.num_actions,
        first.info,
    )
