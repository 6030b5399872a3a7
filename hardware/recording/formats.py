"""The files of a recording (``RUN/recording/``), their writers and readers.

- ``arm_states.jsonl``: one JSON object per line, one per arm state the run published (the
  state read with each ultrasound frame, ``event: "frame"``, and with each RGB-D capture,
  ``event: "capture"``): ``time_s`` (arm clock, s), ``q`` (rad), ``dq`` (rad/s), ``tau`` (N·m),
  ``wrench`` (N, N·m, base frame B), ``flange_pose`` (``T_B^E``, 4×4 row-major, metres),
  ``in_contact``, ``wrench_measured_in``, ``host_time_s`` and ``source_time_s`` (the device's
  own timestamp, s). Floats are written with Python's shortest round-trip repr, so a state
  read back is bit-identical to the one written.
- ``ultrasound.seq.nrrd``: a 3D Slicer volume sequence: one 4-D NRRD whose axis 0 is a
  ``list`` axis of frames and axes 1–3 are the frame's I (image columns, x), J (rows, y) and K
  (a one-voxel slice axis). ``space directions``/``space origin`` map IJK to the probe frame U
  in millimetres (``T_U^F``, the same matrix as the live view's IMAGE); per frame the PLUS
  keys ``Seq_FrameNNNN_ProbeToReferenceTransform`` (``T_B^U`` in mm, 16 numbers row-major,
  the reference being the robot base B), ``…TransformStatus`` (``OK``/``INVALID``),
  ``Seq_FrameNNNN_Timestamp`` (device clock, s), and Slicer's ``axis 0 index values`` (the
  same timestamps) with ``axis 0 index type:=numeric``. Written when the run ends; during the
  run the frames go to ``ultrasound.frames.u8`` and ``ultrasound.frames.jsonl`` (appended and
  flushed per frame), which :func:`read_ultrasound` also reads, so a run killed before its end
  keeps its frames.
- ``camera_NNN.db3``: each capture as a RealSense recording
  (:func:`autobiopsy.hardware.realsense.recording.record_captures`).
- ``atlas.json``: the atlas the registration step loaded (an :class:`~autobiopsy.model.Atlas`
  record, the atlas JSON file ``workflow.atlas`` takes).
- ``scan_path.json``: the scan path the planner planned (a :class:`~autobiopsy.model.ScanPath`
  record: probe poses ``T_B^U`` in metres, sweep and index of each).
- ``recording.json``: the manifest: format version, the arm's nominal tool model, the files.

Probe poses in the sequence are interpolated from the arm states at the frame's timestamp
(:func:`interpolate_pose`: linear in position, SLERP in rotation), on the host clock when
both streams carry one, else on the device clocks (one clock in simulation).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from autobiopsy.devices import ArmState
from autobiopsy.errors import ProtocolError
from autobiopsy.hardware.igtl.geometry import image_to_probe_mm
from autobiopsy.model import Pose, UltrasoundFrame

__all__ = [
    "ARM_STATES",
    "ATLAS",
    "FORMAT",
    "FRAMES_META",
    "FRAMES_RAW",
    "MANIFEST",
    "SCAN_PATH",
    "SEQ_NRRD",
    "ArmStateLine",
    "JsonLinesWriter",
    "RecordingError",
    "UltrasoundFrames",
    "UltrasoundSequenceWriter",
    "arm_state_from_json",
    "arm_state_to_json",
    "camera_file",
    "image_to_probe_mm",
    "interpolate_pose",
    "read_arm_states",
    "read_json_lines",
    "read_manifest",
    "read_ultrasound",
    "write_seq_nrrd",
]

FORMAT = "autobiopsy-recording/1"
MANIFEST = "recording.json"
ATLAS = "atlas.json"
SCAN_PATH = "scan_path.json"
ARM_STATES = "arm_states.jsonl"
SEQ_NRRD = "ultrasound.seq.nrrd"
FRAMES_RAW = "ultrasound.frames.u8"
FRAMES_META = "ultrasound.frames.jsonl"
PROBE_KEY = "ProbeToReference"


class RecordingError(ProtocolError):
    """A recording file is missing, truncated or holds something its format does not allow;
    the message starts with the file (and line) at fault."""


def camera_file(index: int) -> str:
    """The name of the ``index``-th capture's ``.db3`` in a recording folder."""
    return f"camera_{index:03d}.db3"


# --- JSON lines -----------------------------------------------------------------------------
class JsonLinesWriter:
    """Appends one JSON object per line to ``path`` and flushes after each, so a process that
    dies keeps every line written before it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[str] | None = path.open("a", encoding="utf-8")

    def write(self, obj: dict[str, Any]) -> None:
        """Append ``obj`` (finite numbers only) as one line."""
        if self._file is None:
            raise ValueError(f"{self.path} is closed")
        self._file.write(json.dumps(obj, allow_nan=False, separators=(",", ":")) + "\n")
        self._file.flush()

    def close(self) -> None:
        """Close the file. Idempotent."""
        if self._file is not None:
            self._file.close()
            self._file = None


def read_json_lines(path: Path) -> Iterator[tuple[int, dict[str, Any]]]:
    """``(line number, object)`` of every line of ``path``; a last line cut short by a crash
    (no newline, not JSON) is dropped.

    Raises:
        RecordingError: a missing file, or a line that is not a JSON object (``FILE:LINE``).
    """
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{path}: unreadable ({exc})") from None
    lines = text.split("\n")
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            if n == len(lines):  # the unterminated tail of a killed writer
                return
            raise RecordingError(f"{path}:{n}: not JSON ({exc.msg})") from None
        if not isinstance(obj, dict):
            raise RecordingError(f"{path}:{n}: not a JSON object")
        yield n, obj


# --- arm states -----------------------------------------------------------------------------
def _floats(a: Any) -> list[Any]:
    return np.asarray(a, dtype=np.float64).tolist()


def arm_state_to_json(state: ArmState, *, event: str, index: int) -> dict[str, Any]:
    """One line of ``arm_states.jsonl`` for ``state`` (see the module docstring); ``event``
    says what it was read with (``frame``/``capture``) and ``index`` which one."""
    return {
        "event": event, "index": int(index), "time_s": float(state.time_s),
        "host_time_s": state.host_time_s, "source_time_s": state.source_time_s,
        "q": _floats(state.q), "dq": _floats(state.dq), "tau": _floats(state.tau),
        "wrench": _floats(state.wrench), "flange_pose": _floats(state.flange_pose.matrix),
        "in_contact": state.in_contact, "wrench_measured_in": state.wrench_measured_in,
    }


def arm_state_from_json(obj: dict[str, Any]) -> ArmState:
    """The :class:`ArmState` of one ``arm_states.jsonl`` line.

    Raises:
        ValueError, KeyError, TypeError: a field missing or of the wrong shape (pydantic's
            ``ValidationError`` is a ``ValueError``).
    """
    pose = obj["flange_pose"]
    return ArmState(
        time_s=obj["time_s"], q=obj["q"], dq=obj["dq"], tau=obj["tau"], wrench=obj["wrench"],
        flange_pose=Pose(matrix=pose, parent="B", child="E"), in_contact=obj["in_contact"],
        wrench_measured_in=obj["wrench_measured_in"], host_time_s=obj["host_time_s"],
        source_time_s=obj["source_time_s"])


@dataclass(frozen=True)
class ArmStateLine:
    """One recorded arm state and what it was read with."""

    event: str
    index: int
    state: ArmState


def read_arm_states(path: Path) -> list[ArmStateLine]:
    """Every state of an ``arm_states.jsonl``, in file order.

    Raises:
        RecordingError: missing file, or a line that is not an arm state (``FILE:LINE``).
    """
    out: list[ArmStateLine] = []
    for n, obj in read_json_lines(path):
        try:
            out.append(ArmStateLine(str(obj["event"]), int(obj["index"]),
                                    arm_state_from_json(obj)))
        except (KeyError, TypeError, ValueError) as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RecordingError(f"{path}:{n}: not an arm state ({first})") from None
    return out


# --- interpolation --------------------------------------------------------------------------
def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s,
             (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s,
             (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s,
             (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s,
             0.25 * s]
    v = np.array(q)
    return v / np.linalg.norm(v)


def _matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    d = float(q0 @ q1)
    if d < 0.0:  # the shorter way round
        q1, d = -q1, -d
    if d > 1.0 - 1e-12:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(min(d, 1.0))
    s = math.sin(theta)
    return (math.sin((1.0 - u) * theta) * q0 + math.sin(u * theta) * q1) / s


def interpolate_pose(times: Sequence[float], matrices: Sequence[np.ndarray],
                     t: float) -> tuple[np.ndarray, bool]:
    """The rigid transform at time ``t`` from samples ``matrices[i]`` (4×4, metres) at
    ``times[i]`` (seconds, non-decreasing): linear in translation, SLERP in rotation between
    the two samples around ``t``. A sample at exactly ``t`` is returned as it is.

    Returns:
        ``(matrix, inside)``: ``inside`` is False when ``t`` lies outside the samples' span
        (the nearest sample is returned) or there are none (identity).
    """
    n = len(times)
    if n == 0:
        return np.eye(4), False
    ts = np.asarray(times, dtype=np.float64)
    if t < ts[0] or t > ts[-1]:
        return np.array(matrices[0 if t < ts[0] else -1], dtype=np.float64), False
    hit = np.flatnonzero(ts == t)
    if hit.size:
        return np.array(matrices[int(hit[-1])], dtype=np.float64), True
    i = int(np.searchsorted(ts, t, side="right"))  # ts[i-1] < t < ts[i]
    t0, t1 = float(ts[i - 1]), float(ts[i])
    u = (t - t0) / (t1 - t0)
    A, B = np.asarray(matrices[i - 1], dtype=np.float64), np.asarray(matrices[i],
                                                                      dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = _matrix(_slerp(_quat(A[:3, :3]), _quat(B[:3, :3]), u))
    out[:3, 3] = (1.0 - u) * A[:3, 3] + u * B[:3, 3]
    return out, True


# --- ultrasound sequence --------------------------------------------------------------------
def frame_meta(frame: UltrasoundFrame, probe_mm: np.ndarray | None) -> dict[str, Any]:
    """The per-frame record of ``ultrasound.frames.jsonl``: ``index``, ``timestamp``,
    ``host_time_s``, ``in_contact``, ``spacing_mm``, ``origin_px``, ``shape`` (H, W) and
    ``probe_to_reference_mm`` (``T_B^U`` in mm, row-major; None when unknown)."""
    return {
        "index": int(frame.index), "timestamp": float(frame.timestamp),
        "host_time_s": frame.host_time_s, "in_contact": frame.in_contact,
        "spacing_mm": [float(v) for v in frame.spacing_mm],
        "origin_px": [float(v) for v in frame.origin_px],
        "shape": [int(v) for v in frame.image.shape],
        "probe_to_reference_mm": None if probe_mm is None else _floats(probe_mm),
    }


@dataclass
class UltrasoundFrames:
    """Recorded frames: ``images`` (one (H, W) uint8 array per frame: an (N, H, W) array
    from a sequence file, a list from the parts, where sizes may change) and one
    :func:`frame_meta` dict each."""

    images: Sequence[np.ndarray]
    meta: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.meta)

    def frame(self, k: int) -> UltrasoundFrame:
        """Frame ``k`` as the ultrasound device returned it (no probe pose)."""
        m = self.meta[k]
        return UltrasoundFrame(image=self.images[k], spacing_mm=tuple(m["spacing_mm"]),
                               origin_px=tuple(m["origin_px"]), timestamp=m["timestamp"],
                               host_time_s=m["host_time_s"], in_contact=m["in_contact"],
                               index=m["index"])


def write_seq_nrrd(path: Path, frames: UltrasoundFrames) -> Path:
    """Write ``frames`` as a 3D Slicer volume sequence (see the module docstring); all frames
    must share one size, spacing and origin (one geometry per sequence file).

    Raises:
        ValueError: no frames, or frames of different geometry.
    """
    import nrrd

    if not len(frames):
        raise ValueError("no frames to write")
    first = frames.meta[0]
    for m in frames.meta:
        if (m["shape"], m["spacing_mm"], m["origin_px"]) != (first["shape"],
                                                              first["spacing_mm"],
                                                              first["origin_px"]):
            raise ValueError(f"frame {m['index']} has another geometry than frame "
                             f"{first['index']}")
    ijk = image_to_probe_mm(first["spacing_mm"], first["origin_px"])
    header: dict[str, Any] = {
        "type": "uint8", "dimension": 4, "space": "right-anterior-superior",
        "kinds": ["list", "domain", "domain", "domain"], "labels": ["frame", "", "", ""],
        "space directions": np.vstack([np.full(3, np.nan), ijk[:3, :3].T]),
        "space origin": ijk[:3, 3], "encoding": "gzip", "endian": "little",
        "DataNodeClassName": "vtkMRMLScalarVolumeNode",
        "axis 0 index type": "numeric", "axis 0 index name": "time",
        "axis 0 index unit": "s",
        "axis 0 index values": " ".join(repr(float(m["timestamp"])) for m in frames.meta),
        "autobiopsy_geometry": json.dumps({"spacing_mm": first["spacing_mm"],
                                           "origin_px": first["origin_px"]}),
    }
    for k, m in enumerate(frames.meta):
        probe = m["probe_to_reference_mm"]
        header[f"Seq_Frame{k:04d}_Timestamp"] = repr(float(m["timestamp"]))
        header[f"Seq_Frame{k:04d}_{PROBE_KEY}Transform"] = " ".join(
            repr(float(v)) for v in np.asarray(probe if probe is not None else np.eye(4),
                                               dtype=np.float64).ravel())
        header[f"Seq_Frame{k:04d}_{PROBE_KEY}TransformStatus"] = (
            "OK" if probe is not None else "INVALID")
        header[f"Seq_Frame{k:04d}_autobiopsy"] = json.dumps(
            {key: m[key] for key in ("index", "host_time_s", "in_contact")},
            separators=(",", ":"))
    data = np.ascontiguousarray(np.stack(frames.images).transpose(0, 2, 1))[..., None]  # N,I,J,K
    custom = {k: "string" for k in header
              if k.startswith(("Seq_", "axis 0", "DataNode", "autobiopsy"))}
    nrrd.write(str(path), data, header, index_order="F", custom_field_map=custom,
               compression_level=1)
    return path


def _read_seq_nrrd(path: Path) -> UltrasoundFrames:
    import nrrd

    try:
        data, header = nrrd.read(str(path), index_order="F")
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing") from None
    except Exception as exc:  # pynrrd raises many types for a damaged file
        raise RecordingError(f"{path}: not a readable NRRD ({type(exc).__name__}: "
                             f"{str(exc)[:120]})") from None
    if (data.ndim != 4 or data.dtype != np.uint8 or data.shape[3] != 1
            or list(header.get("kinds", [])) != ["list", "domain", "domain", "domain"]):
        raise RecordingError(f"{path}: not an ultrasound sequence (uint8, kinds list domain "
                             f"domain domain, one slice), got {data.dtype} {data.shape}")
    try:  # exact values (the IJK matrix holds their products)
        geometry = json.loads(header["autobiopsy_geometry"])
        spacing = [float(v) for v in geometry["spacing_mm"]]
        origin = [float(v) for v in geometry["origin_px"]]
    except (KeyError, TypeError, ValueError):
        raise RecordingError(f"{path}: no autobiopsy_geometry key (spacing, origin)") from None
    images = np.ascontiguousarray(data[..., 0].transpose(0, 2, 1))
    meta: list[dict[str, Any]] = []
    try:
        for k in range(images.shape[0]):
            extra = json.loads(header[f"Seq_Frame{k:04d}_autobiopsy"])
            ok = header[f"Seq_Frame{k:04d}_{PROBE_KEY}TransformStatus"] == "OK"
            probe = [float(v) for v in header[f"Seq_Frame{k:04d}_{PROBE_KEY}Transform"].split()]
            meta.append({
                "index": extra["index"], "host_time_s": extra["host_time_s"],
                "in_contact": extra["in_contact"],
                "timestamp": float(header[f"Seq_Frame{k:04d}_Timestamp"]),
                "spacing_mm": spacing, "origin_px": origin,
                "shape": [int(images.shape[1]), int(images.shape[2])],
                "probe_to_reference_mm": np.reshape(probe, (4, 4)).tolist() if ok else None})
    except (KeyError, ValueError, TypeError) as exc:
        raise RecordingError(f"{path}: frame {len(meta)}'s keys are missing or damaged "
                             f"({type(exc).__name__}: {exc})") from None
    return UltrasoundFrames(images=list(images), meta=meta)


def _read_parts(folder: Path) -> UltrasoundFrames:
    raw_path, meta_path = folder / FRAMES_RAW, folder / FRAMES_META
    meta = [obj for _, obj in read_json_lines(meta_path)]
    try:
        raw = np.fromfile(raw_path, dtype=np.uint8)
    except FileNotFoundError:
        raise RecordingError(f"{raw_path}: missing") from None
    images: list[np.ndarray] = []
    offset = 0
    for k, m in enumerate(meta):
        try:
            h, w = (int(v) for v in m["shape"])
        except (KeyError, TypeError, ValueError):
            raise RecordingError(f"{meta_path}:{k + 1}: no frame shape") from None
        if offset + h * w > raw.size:  # a frame whose pixels were not all written
            meta = meta[:k]
            break
        images.append(raw[offset:offset + h * w].reshape(h, w))
        offset += h * w
    return UltrasoundFrames(images=images, meta=meta)


def read_ultrasound(folder: Path) -> UltrasoundFrames:
    """The frames of a recording folder: ``ultrasound.seq.nrrd`` when the run ended, else the
    per-frame parts a killed run left.

    Raises:
        RecordingError: neither is there, or the file is damaged (the message names it).
    """
    seq = folder / SEQ_NRRD
    if seq.exists():
        return _read_seq_nrrd(seq)
    if (folder / FRAMES_META).exists():
        return _read_parts(folder)
    raise RecordingError(f"{seq}: missing (and no {FRAMES_META} of an unfinished run)")


class UltrasoundSequenceWriter:
    """Collects the frames of a run: each :meth:`append` writes the pixels and the frame's
    record to the part files and flushes them; :meth:`close` writes ``ultrasound.seq.nrrd``
    from them and removes the parts."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self._raw: IO[bytes] | None = (folder / FRAMES_RAW).open("ab")
        self._meta = JsonLinesWriter(folder / FRAMES_META)
        self.count = 0

    def append(self, frame: UltrasoundFrame, probe_mm: np.ndarray | None) -> None:
        """Keep ``frame`` with its ``T_B^U`` in millimetres (None: unknown)."""
        if self._raw is None:
            raise ValueError(f"{self.folder / FRAMES_RAW} is closed")
        self._raw.write(np.ascontiguousarray(frame.image, dtype=np.uint8).tobytes())
        self._raw.flush()
        self._meta.write(frame_meta(frame, probe_mm))
        self.count += 1

    def close(self) -> Path | None:
        """Write the sequence file (None when no frame was recorded) and drop the parts.
        Idempotent. A failure to write it leaves the parts (which replay reads)."""
        if self._raw is None:
            return None
        self._raw.close()
        self._raw = None
        self._meta.close()
        if not self.count:
            (self.folder / FRAMES_RAW).unlink(missing_ok=True)
            (self.folder / FRAMES_META).unlink(missing_ok=True)
            return None
        frames = _read_parts(self.folder)
        tmp = self.folder / (SEQ_NRRD + ".part")
        write_seq_nrrd(tmp, frames)
        tmp.replace(self.folder / SEQ_NRRD)
        (self.folder / FRAMES_RAW).unlink(missing_ok=True)
        (self.folder / FRAMES_META).unlink(missing_ok=True)
        return self.folder / SEQ_NRRD


def read_manifest(folder: Path) -> dict[str, Any]:
    """``recording.json`` of a recording folder.

    Raises:
        RecordingError: missing, not JSON, or of another format.
    """
    path = folder / MANIFEST
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RecordingError(f"{path}: missing (not a --record run folder?)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordingError(f"{path}: unreadable ({exc})") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise RecordingError(f"{path}: not a recording of format {FORMAT}")
    return obj
