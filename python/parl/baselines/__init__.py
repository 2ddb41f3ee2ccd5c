"""The BabyAI baselines of the paper's Table 1: End-to-End and High-Level, BC and A2C.

``samples`` (behaviour-cloning samples, the instruction vocabulary), ``envs`` (gymnasium envs for
A2C and evaluation), ``a2c`` (stable-baselines3 A2C with a FiLM features extractor),
``evaluate`` (test tasks of a Table 1 column, results files) and ``cli`` (``parl baselines``).
"""
