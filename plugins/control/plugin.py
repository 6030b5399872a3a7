"""Registers the probe motion controllers (kind ``controller``): ``position`` and
``impedance`` (entry point ``autobiopsy.plugins``)."""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec
from autobiopsy.plugins.control.impedance import ImpedanceConfig, ImpedanceController
from autobiopsy.plugins.control.position import PositionConfig, PositionController


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components."""
    return [
        ComponentSpec(kind="controller", name="position", config=PositionConfig,
                      factory=PositionController,
                      summary="IK + minimum-jerk joint moves, no force feedback"),
        ComponentSpec(kind="controller", name="impedance", config=ImpedanceConfig,
                      factory=ImpedanceController,
                      summary="Cartesian impedance (pinocchio) with a contact-force loop; "
                              "configures built-in impedance on arms that have it"),
    ]
