"""Reading and writing calibration files (YAML).

A calibration file holds the latest result of each kind (see
:class:`~autobiopsy.calibration.model.CalibrationFile`)::

    date: '2026-12-15T10:40:00+00:00'
    profile: profiles/sim-impedance.yaml
    results:
      hand-eye:
        kind: hand-eye
        method: charuco
        T_E_C: [[1, 0, 0, 0.0], [0, 1, 0, 0.09], [0, 0, 1, 0.06], [0, 0, 0, 1]]  # metres
        residual_before: {reprojection_rms_px: 9.1}
        residual_after: {reprojection_rms_px: 0.2}
        views: {used: 12, rejected: 0, reasons: []}

A profile points to one with ``calibration: FILE`` (relative to the profile's folder).
Every problem in a file is reported as ``FILE:LINE: dotted.key: message``.
"""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from autobiopsy.calibration.model import CalibrationFile, CalibrationResult
from autobiopsy.errors import ConfigError
from autobiopsy.profiles.yamlsource import SourceMap, load_yaml


def resolve(ref: str | Path, profile_source: str = "") -> Path:
    """The file ``calibration: ref`` of the profile ``profile_source`` names (relative paths
    are relative to the profile's folder)."""
    path = Path(ref)
    if not path.is_absolute() and profile_source:
        path = Path(profile_source).parent / path
    return path


def read(path: str | Path) -> CalibrationFile:
    """The calibration file at ``path``.

    Raises:
        ConfigError: ``FILE:LINE: key: message`` for a missing, malformed or invalid file.
    """
    file = Path(path)
    if not file.is_file():
        raise ConfigError([f"{file}: no such calibration file (write one with "
                           "`autobiopsy calibrate KIND PROFILE --out FILE`)"])
    data, smap = load_yaml(file)
    if not isinstance(data, dict):
        raise ConfigError([f"{file}:1: (calibration): a calibration file is a mapping with "
                           "date, profile and results"])
    try:
        return CalibrationFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_problems(exc, smap, str(file))) from None


def read_or_empty(path: str | Path, profile: str = "") -> CalibrationFile:
    """The file at ``path`` if it exists, else an empty one (for merging a new result in)."""
    file = Path(path)
    return read(file) if file.exists() else CalibrationFile(profile=profile)


def write(path: str | Path, calibration: CalibrationFile) -> Path:
    """Write ``calibration`` to ``path`` (folders created); returns the path."""
    file = Path(path)
    file.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(calibration.to_data(), sort_keys=False, default_flow_style=None,
                          width=100)
    file.write_text("# autobiopsy calibration file (autobiopsy calibrate); metres, radians, "
                    "seconds\n" + text, encoding="utf-8")
    return file


def update(path: str | Path, result: CalibrationResult, profile: str = "") -> CalibrationFile:
    """Merge ``result`` into the file at ``path`` (created if missing; the other kinds'
    results kept) and write it back; returns the new contents."""
    merged = read_or_empty(path, profile).merged(result, profile)
    write(path, merged)
    return merged


def _problems(exc: ValidationError, smap: SourceMap, file: str) -> list[str]:
    out = []
    for err in exc.errors():
        loc = tuple(str(p) for p in err["loc"])
        origin = smap.find(loc)
        where = str(origin) if origin is not None else file
        out.append(f"{where}: {'.'.join(loc) or '(calibration)'}: {err['msg']}")
    return out


__all__ = ["read", "read_or_empty", "resolve", "update", "write"]
