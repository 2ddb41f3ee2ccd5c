"""Environments: ``parl.envs.babyai`` (minigrid) and ``parl.envs.kitchen`` (PyBullet).

Each is imported on its own, so one domain's optional dependencies are not needed for the other.
"""
