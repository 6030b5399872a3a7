"""Registers ``ultrasound: plus-igtl`` with autobiopsy (entry point ``autobiopsy.plugins``).

Config and factory are named by reference (``"module:attr"``): listing or validating
imports only :mod:`~autobiopsy.hardware.igtl.config`, never pyigtl.
"""

from __future__ import annotations

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec


@hookimpl
def autobiopsy_components() -> list[ComponentSpec]:
    """This package's components."""
    return [
        ComponentSpec(kind="ultrasound", name="plus-igtl",
                      config="autobiopsy.hardware.igtl.config:PlusIgtlConfig",
                      factory="autobiopsy.hardware.igtl.source:make_ultrasound",
                      summary="B-mode frames from a PLUS server over OpenIGTLink (IMAGE, "
                              "CRC-checked, reconnecting)"),
    ]
