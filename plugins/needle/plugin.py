"""Registers the needle planners (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.plugins.needle.config`.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The ``ings`` needle planner."""
    return [ComponentSpec(kind="needle_planner", name="ings",
                          config="autobiopsy.plugins.needle.config:IngsConfig",
                          factory="autobiopsy.plugins.needle.ings:IngsPlanner",
                          summary="INGS: probe over the lesion, guide angle and depth")]
