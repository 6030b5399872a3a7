"""Registers the scan planners (entry point ``autobiopsy.plugins``)."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The ``multi-sweep`` scan planner."""
    from autobiopsy.plugins.planning.multi_sweep import MultiSweepConfig, MultiSweepPlanner

    return [ComponentSpec(kind="planner", name="multi-sweep", config=MultiSweepConfig,
                          factory=MultiSweepPlanner,
                          summary="n sweeps x m poses over the ROI, probe along the normals")]
