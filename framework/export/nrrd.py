"""NRRD (teem format, version 4) writer and reader for :class:`~autobiopsy.volume.Volume`.

The file is a text header then the raw or gzip-compressed samples, first axis fastest::

    NRRD0004
    type: uint8
    dimension: 3
    space: left-posterior-superior
    sizes: 120 80 60
    space directions: (-1,0,0) (0,-1,0) (0,0,1)
    kinds: domain domain domain
    endian: little
    encoding: gzip
    space origin: (-400,-150,20)
    space units: "mm" "mm" "mm"

``space origin`` is the centre of the first voxel and each ``space directions`` vector is one
voxel step along an array axis, both in millimetres of the patient space; B maps to Slicer's RAS
as described in :mod:`autobiopsy.export.space` (so in LPS the x and y components are negated).
Errors raise :class:`~autobiopsy.errors.StageError`.
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import numpy as np

from autobiopsy.errors import StageError
from autobiopsy.export.space import NRRD_SPACE, Space, base_to_space_mm, space_mm_to_base
from autobiopsy.volume import Volume

__all__ = ["read_nrrd", "read_nrrd_header", "write_nrrd"]

_TYPES: dict[str, str] = {
    "uint8": "uint8", "int8": "int8", "uint16": "uint16", "int16": "int16",
    "uint32": "uint32", "int32": "int32", "float32": "float", "float64": "double",
}
_FROM_NRRD: dict[str, str] = {
    "uchar": "uint8", "unsigned char": "uint8", "uint8": "uint8", "uint8_t": "uint8",
    "signed char": "int8", "int8": "int8", "int8_t": "int8",
    "short": "int16", "int16": "int16", "int16_t": "int16",
    "ushort": "uint16", "unsigned short": "uint16", "uint16": "uint16", "uint16_t": "uint16",
    "int": "int32", "int32": "int32", "int32_t": "int32",
    "uint": "uint32", "unsigned int": "uint32", "uint32": "uint32", "uint32_t": "uint32",
    "float": "float32", "double": "float64",
}


def _num(v: float) -> str:
    x = round(float(v), 9) + 0.0  # drop float noise below a picometre, and negative zeros
    return repr(x).removesuffix(".0") if x.is_integer() else repr(x)


def _vec(v: np.ndarray) -> str:
    return "(" + ",".join(_num(x) for x in v) + ")"


def write_nrrd(path: str | Path, volume: Volume, *, encoding: str = "gzip",
               space: Space = "LPS") -> Path:
    """Write ``volume`` to ``path`` (``.nrrd``) and return the path.

    Args:
        path: output file.
        volume: the volume (B, metres).
        encoding: ``gzip`` or ``raw``.
        space: patient space of the header, ``LPS`` (default) or ``RAS``.
    """
    if encoding not in ("gzip", "raw"):
        raise StageError(f"NRRD encoding must be gzip or raw, got {encoding!r}")
    if space not in NRRD_SPACE:
        raise StageError(f"space must be LPS or RAS, got {space!r}")
    data = np.asarray(volume.data)
    if data.ndim != 3:
        raise StageError(f"volume data must be 3-D, got shape {data.shape}")
    if data.dtype.name not in _TYPES:
        raise StageError(f"unsupported voxel type {data.dtype}")
    directions = [base_to_space_mm(np.eye(3)[k] * volume.spacing_m[k], space) for k in range(3)]
    origin = base_to_space_mm(volume.origin_m, space)
    header = [
        "NRRD0004",
        "# autobiopsy US volume; base frame B written as RAS (x Right, y Anterior, z Superior)",
        f"type: {_TYPES[data.dtype.name]}",
        "dimension: 3",
        f"space: {NRRD_SPACE[space]}",
        "sizes: " + " ".join(str(n) for n in data.shape),
        "space directions: " + " ".join(_vec(d) for d in directions),
        "kinds: domain domain domain",
        "endian: little",
        f"encoding: {encoding}",
        f"space origin: {_vec(origin)}",
        'space units: "mm" "mm" "mm"',
    ]
    raw = np.asarray(data, dtype=data.dtype.newbyteorder("<")).tobytes(order="F")
    body = gzip.compress(raw, compresslevel=6) if encoding == "gzip" else raw
    out = Path(path)
    out.write_bytes(("\n".join(header) + "\n\n").encode("ascii") + body)
    return out


def _split(blob: bytes) -> tuple[dict[str, str], bytes]:
    if not blob.startswith(b"NRRD000"):
        raise StageError("not a NRRD file (magic NRRD000x missing)")
    end = blob.find(b"\n\n")
    if end < 0:
        raise StageError("NRRD header is not terminated by a blank line")
    fields: dict[str, str] = {}
    for line in blob[:end].decode("ascii").splitlines()[1:]:
        if not line or line.startswith("#"):
            continue
        if ":=" in line:  # key/value pairs
            continue
        key, sep, value = line.partition(": ")
        if not sep:
            raise StageError(f"malformed NRRD header line {line!r}")
        fields[key.strip()] = value.strip()
    return fields, blob[end + 2 :]


def read_nrrd_header(path: str | Path) -> dict[str, str]:
    """The header fields of a NRRD file (``{"space": "left-posterior-superior", ...}``)."""
    return _split(Path(path).read_bytes())[0]


def _vectors(text: str) -> list[np.ndarray]:
    groups = re.findall(r"\(([^)]*)\)", text)
    return [np.array([float(x) for x in g.split(",")]) for g in groups]


def read_nrrd(path: str | Path) -> Volume:
    """Read a 3-D NRRD file written by :func:`write_nrrd` (or any axis-aligned LPS/RAS NRRD)
    back into a :class:`Volume` in B, metres."""
    fields, body = _split(Path(path).read_bytes())
    try:
        dtype = np.dtype(_FROM_NRRD[fields["type"]])
        sizes = tuple(int(s) for s in fields["sizes"].split())
        space_name = fields["space"]
        encoding = fields.get("encoding", "raw")
        directions = _vectors(fields["space directions"])
        origin_mm = _vectors(fields.get("space origin", "(0,0,0)"))[0]
    except (KeyError, ValueError, IndexError) as exc:
        raise StageError(f"incomplete NRRD header: {exc}") from exc
    spaces = {v: k for k, v in NRRD_SPACE.items()}
    if space_name not in spaces:
        raise StageError(f"unsupported NRRD space {space_name!r}")
    space: Space = "LPS" if spaces[space_name] == "LPS" else "RAS"
    if len(sizes) != 3 or len(directions) != 3:
        raise StageError("only 3-D volumes are supported")
    if encoding in ("gzip", "gz"):
        body = gzip.decompress(body)
    elif encoding != "raw":
        raise StageError(f"unsupported NRRD encoding {encoding!r}")
    if dtype.itemsize > 1:
        dtype = dtype.newbyteorder("<" if fields.get("endian", "little") == "little" else ">")
    count = int(np.prod(sizes))
    if len(body) < count * dtype.itemsize:
        raise StageError(f"NRRD data has {len(body)} bytes, expected {count * dtype.itemsize}")
    data = np.frombuffer(body, dtype=dtype, count=count).reshape(sizes, order="F")
    steps_b = np.array([space_mm_to_base(d, space) for d in directions])
    spacing = np.diag(steps_b).copy()
    if not np.allclose(steps_b, np.diag(spacing), atol=1e-12) or np.any(spacing <= 0):
        raise StageError("only volumes whose axes run along B's +x, +y, +z can be read")
    return Volume(data=np.ascontiguousarray(data.astype(dtype.newbyteorder("="))),
                  origin_m=space_mm_to_base(origin_mm, space), spacing_m=spacing)
