"""Base class for data crossing stage boundaries."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Record(BaseModel):
    """Immutable, strictly-validated record. numpy arrays are allowed through ``ArraySpec``."""

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)
