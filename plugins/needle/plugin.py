"""Registers the needle planners (entry point ``autobiopsy.plugins``)."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The ``ings`` needle planner."""
    from autobiopsy.plugins.needle.ings import IngsConfig, IngsPlanner

    return [ComponentSpec(kind="needle_planner", name="ings", config=IngsConfig,
                          factory=IngsPlanner,
                          summary="INGS: probe over the lesion, guide angle and depth")]
