"""Registers the scan planners (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.plugins.planning.config`, never SciPy.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The ``multi-sweep`` scan planner."""
    return [ComponentSpec(kind="planner", name="multi-sweep",
                          config="autobiopsy.plugins.planning.config:MultiSweepConfig",
                          factory="autobiopsy.plugins.planning.multi_sweep:MultiSweepPlanner",
                          summary="n sweeps x m poses over the ROI, probe along the normals")]
