"""Registers ``needle_driver: dynamixel-ings`` (entry point ``autobiopsy.plugins``).

Config and factory are named by reference (``"module:attr"``); the module imports
dynamixel_sdk only on connect.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec

_MODULE = "autobiopsy.hardware.dynamixel.needle_guide"


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """The Dynamixel needle guide."""
    return [
        ComponentSpec(kind="needle_driver", name="dynamixel-ings",
                      config=f"{_MODULE}:DxlNeedleConfig", factory=f"{_MODULE}:make_needle_driver",
                      summary="INGS needle guide: two XC330-T288 on Dynamixel Protocol 2.0"),
    ]
