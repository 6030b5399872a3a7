"""Base classes: :class:`Record` for data crossing stage boundaries, :class:`Config` for the
parameters of a plugin or device.

Both refuse unknown fields and non-finite floats: a ``float`` field (also inside a tuple or a
dict) rejects ``nan``, ``inf`` and ``-inf`` (and their YAML spellings ``.nan``, ``.inf``), so a
value such as ``force_limit_n: .inf`` cannot switch a safety check off. A field that means
"no limit" is declared ``float | None`` instead. numpy arrays are checked by
:class:`~autobiopsy.arrays.ArraySpec`, which rejects NaN and infinity too.
"""

from __future__ import annotations

from typing import Any, Self

import numpy as np
from pydantic import BaseModel, ConfigDict

__all__ = ["Config", "Record"]


class Record(BaseModel):
    """Immutable, strictly-validated record. numpy arrays are allowed through ``ArraySpec``
    (stored as read-only copies); floats must be finite. Defaults are validated too, so an
    array default (``Field(default_factory=lambda: np.zeros(6))``) is read-only as well."""

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True,
                              allow_inf_nan=False, validate_default=True)

    # numpy gives a deep copy or an unpickled array its own, writeable buffer: a copied or
    # unpickled record makes its arrays read-only again.
    def __deepcopy__(self, memo: dict[int, Any] | None = None) -> Self:
        out = super().__deepcopy__(memo)
        _freeze(list(out.__dict__.values()))
        return out

    def __setstate__(self, state: dict[Any, Any]) -> None:
        super().__setstate__(state)
        _freeze(list(self.__dict__.values()))


def _freeze(value: Any) -> None:
    """Make every numpy array in ``value`` (lists, tuples and dicts of them) read-only."""
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, list | tuple):
        for v in value:
            _freeze(v)
    elif isinstance(value, dict):
        for v in value.values():
            _freeze(v)


class Config(BaseModel):
    """Base of every plugin's and device's parameters (``params:`` of a profile slot).

    Unknown keys are refused (a misspelt key is an error, not a silent default) and floats
    must be finite. Cross-field rules belong in a ``model_validator`` of the subclass, so that
    ``autobiopsy validate`` reports them with the profile's file and line, before a run.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
