"""The nested chain of locked rooms used by Key-Door and All-Objects.

Three rooms L1-L2-L3 form a path in the 3x3 room grid; L1's only door is a locked door from a free
room, L2's from L1, L3's from L2 ("recursively locked"). The six free rooms are joined by open
doors. The key of L1 lies in a free room, the key of L2 in L1, the key of L3 in L2, so reaching
depth ``d`` (inside L_d) takes the chain ``pick-up k1, open L1, ..., pick-up k_d, open L_d``.
"""

from __future__ import annotations

from minigrid.core.world_object import Door, Key

from parl.envs.babyai.base import CHAIN_TOPOLOGIES, BabyAIEnv, Reject, Room, _adjacent

ROOMS: list[Room] = [(i, j) for j in range(3) for i in range(3)]


def sample_lock_colours(
    env: BabyAIEnv, fixed: dict[int, str] | None = None, avoid: tuple[str, ...] = ()
) -> list[str]:
    """Three distinct lock colours (L1, L2, L3), honouring ``fixed`` {index: colour}, none in
    ``avoid``."""
    fixed = fixed or {}
    pool = [c for c in env.options.lock_colours() if c not in fixed.values() and c not in avoid]
    if len(pool) < 3 - len(fixed):
        raise Reject("too few lock colours")
    order = [pool[int(i)] for i in env.np_random.permutation(len(pool))]
    out = []
    for i in range(3):
        out.append(fixed[i] if i in fixed else order.pop())
    return out


def build_chain(
    env: BabyAIEnv, colours: list[str]
) -> tuple[list[Door], list[Key], list[list[Room]]]:
    """Build the rooms, locked doors and keys; returns locks, keys and rooms by depth 0..3."""
    chain = env._rand_elem(CHAIN_TOPOLOGIES)
    free = [r for r in ROOMS if r not in chain]
    outer = env._rand_elem([f for f in free if _adjacent(f, chain[0])])
    env.connect_rooms(free)
    locks = [
        env.lock(outer, chain[0], colours[0]),
        env.lock(chain[0], chain[1], colours[1]),
        env.lock(chain[1], chain[2], colours[2]),
    ]
    env.place_agent_in(free)
    by_depth = [free, [chain[0]], [chain[1]], [chain[2]]]
    keys = [env.place(Key(c), env._rand_elem(by_depth[i])) for i, c in enumerate(colours)]
    return locks, keys, by_depth


def roles(by_depth: list[list[Room]]) -> dict[Room, str]:
    out = {r: "free" for r in by_depth[0]}
    out.update({by_depth[d][0]: f"L{d}" for d in (1, 2, 3)})
    return out
