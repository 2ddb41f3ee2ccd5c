"""Evaluation: closed-loop success rates on BabyAI test tasks and feasibility F1.

* :func:`parl.eval.harness.evaluate_bundle` / :func:`~parl.eval.harness.evaluate_setting`: run
  test tasks (:data:`parl.eval.tasks.EVAL_SETTINGS`, the paper's Table 1 columns) with the runner
  of :mod:`parl.planning.closed_loop` and a plan source of :mod:`parl.planning.sources`.
* :func:`parl.eval.f1.feasibility_f1`: the F1 table at offsets k .. k+5.
* :mod:`parl.eval.report`: JSON, Markdown and a bar chart in a results directory.
* ``parl eval run|f1|report|sweep|diagnose`` (:mod:`parl.eval.cli`).
"""

from __future__ import annotations

from parl.eval.f1 import feasibility_f1
from parl.eval.harness import SettingResult, check_bundle, evaluate_bundle, evaluate_setting
from parl.eval.tasks import EVAL_SETTINGS, TEST_SEED, EvalSetting

__all__ = [
    "EVAL_SETTINGS",
    "TEST_SEED",
    "EvalSetting",
    "SettingResult",
    "check_bundle",
    "evaluate_bundle",
    "evaluate_setting",
    "feasibility_f1",
]
