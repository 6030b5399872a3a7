"""Registers the evaluators (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.plugins.evaluation.config`.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_PKG = "autobiopsy.plugins.evaluation"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The evaluators."""
    return [ComponentSpec(kind="evaluator", name="ground-truth",
                          config=f"{_PKG}.config:GroundTruthConfig",
                          factory=f"{_PKG}.ground_truth:GroundTruthEvaluator",
                          summary="needle line vs true target, lesion matching (simulation)"),
            ComponentSpec(kind="evaluator", name="us-needle",
                          config=f"{_PKG}.config:UsNeedleConfig",
                          factory=f"{_PKG}.us_needle:UsNeedleEvaluator",
                          summary="needle segmented in the US frames, PCA line vs planned "
                                  "target (lab method)")]
