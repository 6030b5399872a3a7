"""Registers the probe motion controllers (kind ``controller``): ``position`` and
``impedance`` (entry point ``autobiopsy.plugins``).

Configs and factories are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.plugins.control.config`, never pinocchio.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_PKG = "autobiopsy.plugins.control"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components."""
    return [
        ComponentSpec(kind="controller", name="position", config=f"{_PKG}.config:PositionConfig",
                      factory=f"{_PKG}.position:PositionController",
                      summary="IK + minimum-jerk joint moves, no force feedback"),
        ComponentSpec(kind="controller", name="impedance",
                      config=f"{_PKG}.config:ImpedanceConfig",
                      factory=f"{_PKG}.impedance:ImpedanceController",
                      summary="Cartesian impedance (pinocchio) with a contact-force loop; "
                              "configures built-in impedance on arms that have it"),
    ]
