"""Records of a calibration: one :class:`CalibrationResult` per kind, and the
:class:`CalibrationFile` a profile points to (``calibration: FILE``).

Units inside the records are metres, radians and seconds, like the rest of the framework;
residuals carry their unit in their key (``rms_px``, ``rms_mm``, ``rotation_deg``) because they
are read by people.
"""

from __future__ import annotations

import datetime as _dt
from typing import Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
    model_validator,
)

from autobiopsy.model import Pose

CalibrationKind = Literal["hand-eye", "probe", "guide", "time-offset"]
"""What a calibration measures: ``hand-eye`` (``T_E^C``), ``probe`` (``T_E^U``), ``guide`` (the
needle guide's angle-to-pixel relation and offset), ``time-offset`` (US frame latency)."""

KIND_NAMES: tuple[str, ...] = ("hand-eye", "probe", "guide", "time-offset")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Views(_Strict):
    """How many views (poses, frames, guide angles) a calibration used.

    Attributes:
        used: views that entered the fit.
        rejected: views taken but not used (no detection, too few corners, outliers).
        reasons: one short line per rejected view (``view 3: 4 ChArUco corners < 6``).
    """

    used: int = Field(ge=0)
    rejected: int = Field(default=0, ge=0)
    reasons: list[str] = Field(default_factory=list)


class GuideFit(_Strict):
    """The needle guide's fitted angle-to-pixel relation, in this project's pixel convention
    (see ``docs/calibration.md``): ``pixel = slope_px_per_rad * angle_rad + intercept_px``.

    Attributes:
        slope_px_per_rad, intercept_px: the linear relation (pixels of the entry point).
        offset_rad: the systematic guide angle offset the fit implies (true − commanded).
    """

    slope_px_per_rad: float
    intercept_px: float
    offset_rad: float = 0.0


class CalibrationResult(_Strict):
    """What one calibration found.

    Exactly the value of its kind is set: ``T_E_C`` for ``hand-eye``, ``T_E_U`` for ``probe``,
    ``guide`` for ``guide``, ``time_offset_s`` for ``time-offset``.

    Attributes:
        kind: what was calibrated; method: the calibration plugin's name.
        date: when (UTC, ISO 8601).
        T_E_C: flange-to-camera transform (metres), parent ``E``, child ``C``.
        T_E_U: flange-to-probe transform (metres), parent ``E``, child ``U``.
        guide: the guide's fitted relation.
        time_offset_s: a US frame's true acquisition time minus its timestamp, seconds (the
            engine stamps a frame with the arm state at ``timestamp + time_offset_s``).
        residual_before: the residuals with the nominal (CAD) values, unit in each key.
        residual_after: the residuals with the calibrated values, same keys.
        views: the views used and rejected.
        extra: other numbers worth keeping (e.g. the bead position in B, ``bead_b_m``).
    """

    kind: CalibrationKind
    method: str = ""
    date: str = Field(default_factory=lambda: _now())
    T_E_C: Pose | None = None
    T_E_U: Pose | None = None
    guide: GuideFit | None = None
    time_offset_s: float | None = None
    residual_before: dict[str, float] = Field(default_factory=dict)
    residual_after: dict[str, float] = Field(default_factory=dict)
    views: Views = Field(default_factory=lambda: Views(used=0))
    extra: dict[str, float | list[float]] = Field(default_factory=dict)

    @field_validator("T_E_C", "T_E_U", mode="before")
    @classmethod
    def _pose(cls, value: object, info: ValidationInfo) -> object:
        # The file holds a plain 4x4 list; the frames follow from the field (T_E_C: E -> C).
        parent, child = "E", (info.field_name or "T_E_?")[-1]
        if isinstance(value, Pose):
            value = value.matrix
        if isinstance(value, list | tuple | np.ndarray):
            return {"matrix": np.asarray(value, dtype=float), "parent": parent, "child": child}
        return value

    @model_validator(mode="after")
    def _value_of_kind(self) -> CalibrationResult:
        needed = {"hand-eye": "T_E_C", "probe": "T_E_U", "guide": "guide",
                  "time-offset": "time_offset_s"}[self.kind]
        if getattr(self, needed) is None:
            raise ValueError(f"a {self.kind} result needs {needed}")
        return self

    def to_data(self) -> dict[str, object]:
        """Plain data for the YAML file (4x4 lists for the transforms, unset values left out)."""
        out: dict[str, object] = {"kind": self.kind, "method": self.method, "date": self.date}
        for name in ("T_E_C", "T_E_U"):
            pose = getattr(self, name)
            if pose is not None:
                out[name] = [[float(v) for v in row] for row in pose.matrix]
        if self.guide is not None:
            out["guide"] = self.guide.model_dump()
        if self.time_offset_s is not None:
            out["time_offset_s"] = float(self.time_offset_s)
        out["residual_before"] = dict(self.residual_before)
        out["residual_after"] = dict(self.residual_after)
        out["views"] = self.views.model_dump()
        if self.extra:
            out["extra"] = dict(self.extra)
        return out


class CalibrationFile(_Strict):
    """A rig's calibration file: the latest result of each kind.

    Attributes:
        date: when the file was last written (UTC, ISO 8601).
        profile: the profile the calibrations ran on.
        results: kind -> its latest result.
    """

    date: str = Field(default_factory=lambda: _now())
    profile: str = ""
    results: dict[CalibrationKind, CalibrationResult] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _keys_match(self) -> CalibrationFile:
        for key, result in self.results.items():
            if result.kind != key:
                raise ValueError(f"results.{key} holds a {result.kind!r} result")
        return self

    def get(self, kind: str) -> CalibrationResult | None:
        """The result of ``kind``, or None."""
        return self.results.get(kind)  # type: ignore[call-overload]

    def merged(self, result: CalibrationResult, profile: str = "") -> CalibrationFile:
        """This file with ``result`` replacing the result of its kind (the others kept)."""
        results = {**self.results, result.kind: result}
        return CalibrationFile(date=_now(), profile=profile or self.profile, results=results)

    def to_data(self) -> dict[str, object]:
        """Plain data for the YAML file, kinds in :data:`KIND_NAMES` order."""
        return {"date": self.date, "profile": self.profile,
                "results": {k: self.results[k].to_data()
                            for k in KIND_NAMES if k in self.results}}


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()


__all__ = ["KIND_NAMES", "CalibrationFile", "CalibrationKind", "CalibrationResult", "GuideFit",
           "Views"]
