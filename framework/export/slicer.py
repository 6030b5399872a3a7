"""3D Slicer markups point list (``.mrk.json``, markups schema v1.0.3) for lesion centroids.

Each lesion becomes one control point of a ``Fiducial`` markup: ``position`` in millimetres in
the file's ``coordinateSystem`` (``LPS`` by default, or ``RAS``), with B mapped to Slicer's RAS
as described in :mod:`autobiopsy.export.space`, so the points overlay the NRRD volume written by
:mod:`autobiopsy.export.nrrd`. Errors raise :class:`~autobiopsy.errors.StageError`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from autobiopsy.errors import StageError
from autobiopsy.export.space import Space, base_to_space_mm, space_mm_to_base

__all__ = ["SCHEMA", "markups_document", "read_markups", "write_markups"]

SCHEMA = ("https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/"
          "Resources/Schema/markups-schema-v1.0.3.json#")
"""The ``@schema`` identifier Slicer writes (and expects) in markups files."""


def markups_document(points_m: Mapping[str, ArrayLike], *, name: str = "lesions",
                     space: Space = "LPS",
                     descriptions: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The markups JSON document for labelled points in B (metres), as a dict.

    Args:
        points_m: label → (3,) position in B, metres (insertion order is kept).
        name: the markup's name in Slicer.
        space: ``coordinateSystem`` of the positions, ``LPS`` or ``RAS``.
        descriptions: optional label → free-text description.
    """
    if space not in ("LPS", "RAS"):
        raise StageError(f"coordinateSystem must be LPS or RAS, got {space!r}")
    control_points = []
    for i, (label, p) in enumerate(points_m.items(), start=1):
        pos = np.asarray(p, dtype=np.float64).reshape(-1)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise StageError(f"point {label!r} must be 3 finite coordinates, got {p!r}")
        control_points.append({
            "id": str(i),
            "label": str(label),
            "description": (descriptions or {}).get(label, ""),
            "associatedNodeID": "",
            "position": [float(v) for v in base_to_space_mm(pos, space)],
            "orientation": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0]
            if space == "LPS" else [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "selected": True,
            "locked": True,
            "visibility": True,
            "positionStatus": "defined",
        })
    return {
        "@schema": SCHEMA,
        "markups": [{
            "type": "Fiducial",
            "name": name,
            "coordinateSystem": space,
            "coordinateUnits": "mm",
            "locked": True,
            "fixedNumberOfControlPoints": False,
            "labelFormat": "%N-%d",
            "lastUsedControlPointNumber": len(control_points),
            "controlPoints": control_points,
            "measurements": [],
            "display": {"visibility": True, "opacity": 1.0, "color": [1.0, 0.5, 0.0],
                        "selectedColor": [1.0, 0.5, 0.0], "pointLabelsVisibility": True,
                        "glyphType": "Sphere3D", "glyphScale": 2.0, "textScale": 3.0},
        }],
    }


def write_markups(path: str | Path, points_m: Mapping[str, ArrayLike], *,
                  name: str = "lesions", space: Space = "LPS",
                  descriptions: Mapping[str, str] | None = None) -> Path:
    """Write labelled points (B, metres) as a Slicer ``.mrk.json`` file; returns the path."""
    doc = markups_document(points_m, name=name, space=space, descriptions=descriptions)
    out = Path(path)
    out.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return out


def read_markups(path: str | Path) -> dict[str, np.ndarray]:
    """Control points of every markup in a ``.mrk.json`` file: label → (3,) position in B,
    metres (the file's ``coordinateSystem`` and ``coordinateUnits`` mm/um honoured)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
        markups = doc["markups"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise StageError(f"{path}: not a markups file: {exc}") from exc
    out: dict[str, np.ndarray] = {}
    for m in markups:
        space = m.get("coordinateSystem", "LPS")
        if space not in ("LPS", "RAS"):
            raise StageError(f"{path}: unknown coordinateSystem {space!r}")
        units = m.get("coordinateUnits", "mm")
        scale = {"mm": 1.0, "um": 1e-3}.get(units if isinstance(units, str) else units[0])
        if scale is None:
            raise StageError(f"{path}: unknown coordinateUnits {units!r}")
        for k, cp in enumerate(m.get("controlPoints", []), start=1):
            if cp.get("positionStatus", "defined") != "defined" or "position" not in cp:
                continue
            label = cp.get("label") or f"{m.get('name', 'F')}-{k}"
            out[label] = space_mm_to_base(np.asarray(cp["position"], float) * scale, space)
    return out
