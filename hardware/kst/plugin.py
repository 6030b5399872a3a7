"""Registers ``arm: kst-iiwa`` with autobiopsy (entry point ``autobiopsy.plugins``).

Config and factory are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.hardware.kst.config`, never pinocchio.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components."""
    return [
        ComponentSpec(kind="arm", name="kst-iiwa",
                      config="autobiopsy.hardware.kst.config:KstArmConfig",
                      factory="autobiopsy.hardware.kst.arm:make_arm",
                      summary="KUKA iiwa 7 R800 over the KST 1.7 server (direct servo, "
                              "native impedance, force)"),
    ]
