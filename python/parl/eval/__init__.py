"""Evaluation: closed-loop success rates on BabyAI test tasks and feasibility F1.

* :func:`parl.eval.harness.evaluate_bundle` / :func:`~parl.eval.harness.evaluate_setting`: run
  test tasks (:data:`parl.eval.tasks.EVAL_SETTINGS`, the paper's Table 1 columns) in closed loop
  (:func:`parl.eval.closed_loop.run_episode`) with a plan source
  (:class:`~parl.eval.planners.BundleSource` over the Rust planner, or the symbolic
  :class:`~parl.eval.planners.OracleSource`).
* :func:`parl.eval.f1.feasibility_f1`: the F1 table at offsets k .. k+5.
* :mod:`parl.eval.report`: JSON, Markdown and a bar chart under ``results/``.
* ``parl eval run|f1|report`` (:mod:`parl.eval.cli`).
"""

from __future__ import annotations

from parl.eval.closed_loop import FAILURE_KINDS, Episode, Step, failure_kind, run_episode
from parl.eval.f1 import feasibility_f1
from parl.eval.harness import SettingResult, check_bundle, evaluate_bundle, evaluate_setting
from parl.eval.planners import BundleSource, OracleSource, PlanSource, Proposal
from parl.eval.tasks import EVAL_SETTINGS, TEST_SEED, EvalSetting

__all__ = [
    "EVAL_SETTINGS",
    "FAILURE_KINDS",
    "TEST_SEED",
    "BundleSource",
    "Episode",
    "EvalSetting",
    "OracleSource",
    "PlanSource",
    "Proposal",
    "SettingResult",
    "Step",
    "check_bundle",
    "evaluate_bundle",
    "evaluate_setting",
    "failure_kind",
    "feasibility_f1",
    "run_episode",
]
