"""Environments: ``parl.envs.babyai`` (minigrid) and ``parl.envs.kitchen`` (PyBullet).

Each is imported on its own, so one domain's optional dependencies are not needed for the other.
"""

#: The kitchen settings, here so that naming them needs no PyBullet (``parl data collect`` points
#: a kitchen name at ``collect-kitchen``); :data:`parl.envs.kitchen.SETTINGS` is this tuple.
KITCHEN_SETTINGS = ("all-objects", "sink")
