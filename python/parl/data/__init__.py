"""Demonstration records, dataset files and parallel collection.

* :class:`Trajectory` (``records``): one demonstration, segmented by abstract action.
* :func:`collect_trajectory` (``demos``): one BabyAI demonstration by planner + oracle controller,
  optionally ending with an infeasible action (a failure trajectory).
* :func:`collect` (``collect``): N worker processes writing shards atomically, resumable.
* :class:`Dataset` (``dataset``): the reader; :meth:`Dataset.samples` yields training samples.
"""

from __future__ import annotations

from parl.data.dataset import FORMAT, SCHEMA_VERSION, Dataset, Sample, write_shard
from parl.data.records import Trajectory

__all__ = ["FORMAT", "SCHEMA_VERSION", "Dataset", "Sample", "Trajectory", "write_shard"]
