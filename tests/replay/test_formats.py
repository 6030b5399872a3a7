"""The recording's files: arm-state JSON lines and the Slicer sequence round-trip bit for bit,
a killed writer's parts are read back, and poses are interpolated (linear + SLERP)."""

from __future__ import annotations

import json

import nrrd
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from autobiopsy import transforms as tf
from autobiopsy.devices import ArmState
from autobiopsy.hardware.recording.formats import (
    ARM_STATES,
    FRAMES_META,
    FRAMES_RAW,
    SEQ_NRRD,
    JsonLinesWriter,
    RecordingError,
    UltrasoundSequenceWriter,
    arm_state_to_json,
    image_to_probe_mm,
    interpolate_pose,
    read_arm_states,
    read_ultrasound,
)
from autobiopsy.model import Pose, UltrasoundFrame


def random_state(rng: np.random.Generator, t: float) -> ArmState:
    T = tf.make(Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix(),
                rng.normal(size=3))
    return ArmState(time_s=t, q=rng.normal(size=7), dq=rng.normal(size=7),
                    tau=rng.normal(size=7) * 30, flange_pose=Pose(matrix=T, parent="B",
                                                                  child="E"),
                    wrench=rng.normal(size=6), in_contact=bool(rng.integers(2)),
                    wrench_measured_in="U", host_time_s=float(rng.random() * 1e4),
                    source_time_s=None)


def test_arm_states_round_trip_bit_for_bit(tmp_path):
    rng = np.random.default_rng(3)
    states = [random_state(rng, t) for t in (0.1, 1 / 3, 2.7)]
    w = JsonLinesWriter(tmp_path / ARM_STATES)
    for k, s in enumerate(states):
        w.write(arm_state_to_json(s, event="frame", index=k))
    w.close()
    back = read_arm_states(tmp_path / ARM_STATES)
    assert [(b.event, b.index) for b in back] == [("frame", 0), ("frame", 1), ("frame", 2)]
    for a, b in zip(states, back, strict=True):
        s = b.state
        for name in ("q", "dq", "tau", "wrench"):
            assert np.array_equal(getattr(a, name), getattr(s, name))
        assert np.array_equal(a.flange_pose.matrix, s.flange_pose.matrix)
        assert (a.time_s, a.host_time_s, a.in_contact, a.wrench_measured_in) == \
            (s.time_s, s.host_time_s, s.in_contact, s.wrench_measured_in)


def test_a_cut_last_line_is_dropped_and_a_damaged_line_is_named(tmp_path):
    rng = np.random.default_rng(4)
    path = tmp_path / ARM_STATES
    good = json.dumps(arm_state_to_json(random_state(rng, 0.0), event="frame", index=0))
    path.write_text(good + "\n" + good[:40])  # killed mid-line
    assert len(read_arm_states(path)) == 1
    path.write_text(good + "\n{not json\n" + good + "\n")
    with pytest.raises(RecordingError, match=rf"^{path}:2: not JSON"):
        read_arm_states(path)
    path.write_text(good.replace('"q"', '"qq"') + "\n")
    with pytest.raises(RecordingError, match=rf"^{path}:1: not an arm state"):
        read_arm_states(path)


def frames(n: int, rng: np.random.Generator) -> list[UltrasoundFrame]:
    return [UltrasoundFrame(image=rng.integers(0, 256, (24, 16), dtype=np.uint8),
                            spacing_mm=(0.3, 0.2), origin_px=(7.5, 1.0),
                            timestamp=0.1 * k + 1 / 3, host_time_s=None if k else 12.5,
                            in_contact=k != 1, index=k) for k in range(n)]


def probe_mm(k: int) -> np.ndarray:
    T = tf.make(tf.rotz(0.1 * k) @ tf.rotx(0.2), [10.0 * k, 1 / 3, -2.0])
    return T


def test_seq_nrrd_round_trip_and_slicer_keys(tmp_path):
    rng = np.random.default_rng(5)
    fs = frames(3, rng)
    w = UltrasoundSequenceWriter(tmp_path)
    for k, f in enumerate(fs):
        w.append(f, probe_mm(k) if k != 2 else None)
    assert w.close() == tmp_path / SEQ_NRRD
    assert not (tmp_path / FRAMES_RAW).exists() and not (tmp_path / FRAMES_META).exists()

    back = read_ultrasound(tmp_path)
    assert len(back) == 3
    for k, f in enumerate(fs):
        g = back.frame(k)
        assert np.array_equal(g.image, f.image)
        assert (g.timestamp, g.host_time_s, g.in_contact, g.index, g.spacing_mm,
                g.origin_px) == (f.timestamp, f.host_time_s, f.in_contact, f.index,
                                 f.spacing_mm, f.origin_px)
    assert np.array_equal(back.meta[0]["probe_to_reference_mm"], probe_mm(0))
    assert back.meta[2]["probe_to_reference_mm"] is None

    # What 3D Slicer and PLUS read: a 4-D uint8 volume, list axis first, IJK in mm.
    data, h = nrrd.read(str(tmp_path / SEQ_NRRD), index_order="F")
    assert data.shape == (3, 16, 24, 1) and data.dtype == np.uint8
    assert np.array_equal(data[1, :, :, 0], fs[1].image.T)
    assert h["kinds"] == ["list", "domain", "domain", "domain"]
    assert h["labels"][0] == "frame"
    assert h["axis 0 index type"] == "numeric"
    assert [float(v) for v in h["axis 0 index values"].split()] == [f.timestamp for f in fs]
    ijk = image_to_probe_mm((0.3, 0.2), (7.5, 1.0))
    assert np.allclose(h["space directions"][1:], ijk[:3, :3].T)
    assert np.allclose(h["space origin"], ijk[:3, 3])
    assert h["Seq_Frame0001_ProbeToReferenceTransformStatus"] == "OK"
    assert h["Seq_Frame0002_ProbeToReferenceTransformStatus"] == "INVALID"
    assert np.array_equal(np.array(h["Seq_Frame0001_ProbeToReferenceTransform"].split(),
                                   dtype=float).reshape(4, 4), probe_mm(1))
    assert float(h["Seq_Frame0002_Timestamp"]) == fs[2].timestamp


def test_image_to_probe_puts_pixels_where_the_frame_says():
    """Pixel (x, y) at lateral (x - ox)·Sx and depth (y - oy)·Sy of U (mm)."""
    m = image_to_probe_mm((0.3, 0.2), (7.5, 1.0))
    assert np.allclose(m @ [7.5, 1.0, 0, 1], [0, 0, 0, 1])
    assert np.allclose(m @ [10.5, 11.0, 0, 1], [0.9, 0, 2.0, 1])
    assert np.linalg.det(m[:3, :3]) > 0


def test_a_killed_writer_leaves_parts_that_read_back(tmp_path):
    rng = np.random.default_rng(6)
    fs = frames(3, rng)
    w = UltrasoundSequenceWriter(tmp_path)
    for k, f in enumerate(fs):
        w.append(f, probe_mm(k))
    # no close(): the process died (its files are released by the OS, not assembled), and
    # the last frame's pixels were cut short
    assert w._raw is not None
    w._raw.close()
    w._meta.close()
    raw = tmp_path / FRAMES_RAW
    raw.write_bytes(raw.read_bytes()[:-10])
    back = read_ultrasound(tmp_path)
    assert len(back) == 2 and np.array_equal(back.images[1], fs[1].image)


def test_damaged_or_missing_sequences_name_the_file(tmp_path):
    with pytest.raises(RecordingError, match=rf"^{tmp_path / SEQ_NRRD}: missing"):
        read_ultrasound(tmp_path)
    (tmp_path / SEQ_NRRD).write_bytes(b"NRRD0005\ntype: uint8\ndimension: 4\n")
    with pytest.raises(RecordingError, match=rf"^{tmp_path / SEQ_NRRD}: not a readable NRRD"):
        read_ultrasound(tmp_path)


def test_interpolation_against_known_poses():
    A = tf.make(np.eye(3), [0.0, 0.0, 0.0])
    B = tf.make(tf.rotz(np.pi / 2), [1.0, 2.0, -4.0])
    T, inside = interpolate_pose([1.0, 3.0], [A, B], 1.5)  # a quarter of the way
    assert inside
    assert np.allclose(T[:3, 3], [0.25, 0.5, -1.0])
    assert np.allclose(T[:3, :3], tf.rotz(np.pi / 8))
    # a sample at exactly t is returned as it is; outside the span: the nearest, flagged
    assert np.array_equal(interpolate_pose([1.0, 3.0], [A, B], 3.0)[0], B)
    T, inside = interpolate_pose([1.0, 3.0], [A, B], 3.5)
    assert not inside and np.array_equal(T, B)
    assert not interpolate_pose([], [], 0.0)[1]


def test_slerp_matches_scipy_on_random_rotations():
    rng = np.random.default_rng(8)
    rots = Rotation.random(6, random_state=8)
    times = np.sort(rng.random(6)) * 10
    mats = [tf.make(r.as_matrix(), rng.normal(size=3)) for r in rots]
    ref = Slerp(times, rots)
    for t in rng.uniform(times[0], times[-1], 20):
        T, inside = interpolate_pose(times, mats, float(t))
        assert inside
        assert np.allclose(T[:3, :3], ref([t]).as_matrix()[0], atol=1e-12)
