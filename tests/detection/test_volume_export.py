"""US volume compounding, NRRD export/import and the Slicer markups file."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import StageError
from autobiopsy.export.nrrd import read_nrrd, read_nrrd_header, write_nrrd
from autobiopsy.export.slicer import SCHEMA, markups_document, read_markups, write_markups
from autobiopsy.export.space import base_to_space_mm, space_mm_to_base
from autobiopsy.imaging import pixels_to_probe
from autobiopsy.model import Pose, UltrasoundFrame
from autobiopsy.volume import Volume, compound


def sweep(n: int = 11, step_m: float = 0.001) -> list[UltrasoundFrame]:
    """Probe looking down from z = 0.2 m, swept along base y; each image has one bright
    20 × 20 px square at columns 300–319, rows 100–119 (x 8.8–12.6 mm, depth 20–23.8 mm)."""
    frames = []
    for k in range(n):
        img = np.full((128, 512), 40, np.uint8)
        img[100:120, 300:320] = 200
        pose = Pose.from_rt(np.diag([1.0, -1.0, -1.0]), [0.5, k * step_m, 0.2],
                            parent="B", child="U")
        frames.append(UltrasoundFrame(image=img, probe_pose=pose, index=k))
    return frames


def test_compound_places_pixels_in_the_base_frame():
    vol = compound(sweep(), voxel_m=0.001)
    assert vol.data.dtype == np.uint8 and vol.hits is not None
    assert vol.data.shape == vol.hits.shape
    # bright square centre: x = 0.5 + (310 - 256)·0.2 mm, z = 0.2 - 110·0.2 mm, y = any frame
    centre = np.array([[0.5 + 0.0108, 0.005, 0.2 - 0.022]])
    assert vol.sample(centre)[0] == pytest.approx(200, abs=1)
    assert vol.sample([[0.5, 0.005, 0.2 - 0.005]])[0] == pytest.approx(40, abs=1)
    assert np.isnan(vol.sample([[2.0, 0.0, 0.0]])[0])
    # the grid spans the swept range in y (0 to 10 mm, one 1 mm slice per frame), every slice
    # got pixels, and a point beyond the sweep is outside the volume
    assert vol.shape[1] == 11
    assert vol.index_to_base([[0, 0, 0]])[0][1] == pytest.approx(0.0, abs=1e-9)
    assert vol.index_to_base([[0, vol.shape[1] - 1, 0]])[0][1] == pytest.approx(0.010, abs=1e-9)
    assert (vol.hits.sum(axis=(0, 2)) > 0).all()
    assert np.isnan(vol.sample([[0.5108, 0.012, 0.178]])[0])
    assert np.allclose(vol.spacing_m, 0.001)
    assert np.allclose(vol.index_to_base(vol.base_to_index(centre)), centre)


def test_compound_rejects_bad_input():
    with pytest.raises(StageError):
        compound([UltrasoundFrame(image=np.zeros((8, 8), np.uint8))])
    with pytest.raises(StageError):
        compound(sweep(2), voxel_m=0.0)
    with pytest.raises(StageError):
        compound(sweep(2), voxel_m=1e-6)  # far too many voxels


@pytest.mark.parametrize("encoding", ["gzip", "raw"])
@pytest.mark.parametrize("space", ["LPS", "RAS"])
def test_nrrd_header_and_round_trip(tmp_path, encoding, space):
    rng = np.random.default_rng(0)
    vol = Volume(data=rng.integers(0, 255, (7, 5, 3)).astype(np.uint8),
                 origin_m=np.array([0.4, -0.1, 0.05]), spacing_m=np.array([0.001, 0.002, 0.0005]))
    path = write_nrrd(tmp_path / "v.nrrd", vol, encoding=encoding, space=space)
    header = read_nrrd_header(path)
    assert header["type"] == "uint8" and header["dimension"] == 3
    assert list(header["sizes"]) == [7, 5, 3]
    assert header["encoding"] == encoding and header["kinds"] == ["domain"] * 3
    assert header["space units"] == ["mm"] * 3 and "base frame B" in header["autobiopsy_frame"]
    sign = np.array([-1.0, -1.0, 1.0]) if space == "LPS" else np.ones(3)
    assert header["space"] == ("left-posterior-superior" if space == "LPS"
                               else "right-anterior-superior")
    assert np.array_equal(header["space directions"], np.diag(sign * [1.0, 2.0, 0.5]))
    assert np.array_equal(header["space origin"], sign * [400.0, -100.0, 50.0])  # mm
    text = path.read_bytes().split(b"\n\n")[0].decode()
    lps = space == "LPS"
    assert ("space directions: (-1,0,0) (0,-2,0) (0,0,0.5)" if lps
            else "space directions: (1,0,0) (0,2,0) (0,0,0.5)") in text
    assert ("space origin: (-400,100,50)" if lps else "space origin: (400,-100,50)") in text
    blob = path.read_bytes()
    body = blob[blob.index(b"\n\n") + 2:]
    raw = gzip.decompress(body) if encoding == "gzip" else body
    assert raw == vol.data.tobytes(order="F")  # first axis fastest
    back = read_nrrd(path)
    assert np.array_equal(back.data, vol.data)
    assert np.allclose(back.origin_m, vol.origin_m) and np.allclose(back.spacing_m, vol.spacing_m)


def test_nrrd_float_and_errors(tmp_path):
    vol = Volume(data=np.arange(24, dtype=np.float32).reshape(2, 3, 4),
                 origin_m=np.zeros(3), spacing_m=np.full(3, 0.001))
    back = read_nrrd(write_nrrd(tmp_path / "f.nrrd", vol))
    assert back.data.dtype == np.float32 and np.array_equal(back.data, vol.data)
    header = read_nrrd_header(tmp_path / "f.nrrd")
    assert header["type"] == "float" and header["endian"] == "little"
    (tmp_path / "bad.nrrd").write_bytes(b"P5 not a nrrd")
    with pytest.raises(StageError):
        read_nrrd(tmp_path / "bad.nrrd")
    with pytest.raises(StageError):
        write_nrrd(tmp_path / "x.nrrd", vol, encoding="bzip2")


def test_exported_volume_of_a_sweep_round_trips(tmp_path):
    vol = compound(sweep(), voxel_m=0.0005)
    back = read_nrrd(write_nrrd(tmp_path / "scan.nrrd", vol))
    assert np.array_equal(back.data, vol.data)
    p = np.array([[0.5108, 0.004, 0.178]])
    assert back.sample(p)[0] == vol.sample(p)[0] == pytest.approx(200, abs=1)


def test_space_mapping_is_b_as_ras():
    p = np.array([0.5, -0.2, 0.1])
    assert np.allclose(base_to_space_mm(p, "RAS"), [500, -200, 100])
    assert np.allclose(base_to_space_mm(p, "LPS"), [-500, 200, 100])
    assert np.allclose(space_mm_to_base(base_to_space_mm(p, "LPS"), "LPS"), p)


def test_markups_schema_fields_and_round_trip(tmp_path):
    points = {"lesion-0": np.array([0.5, 0.1, 0.05]), "lesion-1": [0.55, -0.02, 0.07]}
    path = write_markups(tmp_path / "lesions.mrk.json", points,
                         descriptions={"lesion-0": "12 mm"})
    doc = json.loads(path.read_text())
    assert doc["@schema"] == SCHEMA and "markups-schema-v1.0.3" in SCHEMA
    (m,) = doc["markups"]
    assert m["type"] == "Fiducial" and m["coordinateSystem"] == "LPS"
    assert m["coordinateUnits"] == "mm"
    cps = m["controlPoints"]
    assert [cp["label"] for cp in cps] == ["lesion-0", "lesion-1"]
    assert cps[0]["position"] == pytest.approx([-500.0, -100.0, 50.0])
    assert cps[0]["description"] == "12 mm"
    for cp in cps:
        assert cp["positionStatus"] == "defined" and len(cp["orientation"]) == 9
        assert {"id", "label", "position", "selected", "locked", "visibility"} <= set(cp)
    back = read_markups(path)
    assert set(back) == set(points)
    for k, v in points.items():
        assert np.allclose(back[k], v)
    ras = markups_document(points, space="RAS")
    assert ras["markups"][0]["controlPoints"][1]["position"] == pytest.approx([550, -20, 70])
    with pytest.raises(StageError):
        markups_document({"bad": [1.0, 2.0]})


def test_nrrd_files_of_the_earlier_hand_written_writer_still_read(tmp_path):
    data = np.arange(2 * 3 * 4, dtype=np.uint16).reshape(2, 3, 4)
    header = "\n".join([
        "NRRD0004",
        "# autobiopsy US volume; base frame B written as RAS (x Right, y Anterior, z Superior)",
        "type: uint16", "dimension: 3", "space: left-posterior-superior", "sizes: 2 3 4",
        "space directions: (-1,0,0) (0,-1.5,0) (0,0,0.5)", "kinds: domain domain domain",
        "endian: little", "encoding: gzip", "space origin: (-412.3,50,12.5)",
        'space units: "mm" "mm" "mm"'])
    path = tmp_path / "old.nrrd"
    path.write_bytes(header.encode() + b"\n\n" + gzip.compress(data.astype("<u2").tobytes("F")))
    back = read_nrrd(path)
    assert np.array_equal(back.data, data) and back.data.dtype == np.uint16
    assert np.allclose(back.origin_m, [0.4123, -0.05, 0.0125], atol=1e-12)
    assert np.allclose(back.spacing_m, [0.001, 0.0015, 0.0005], atol=1e-12)


def test_compound_is_the_mean_of_the_pixels_in_each_voxel():
    """The compiled accumulation (framework/volume_kernel.py) against the definition, pixel by
    pixel: each non-zero sampled pixel goes to the voxel ``rint((R·p + t − origin) / voxel)``
    (float32, as documented), and a voxel holds the rounded mean of its pixels."""
    rng = np.random.default_rng(3)
    frames = []
    for k in range(6):
        img = rng.integers(0, 256, (40, 60), dtype=np.uint8)
        img[:5] = 0
        R = tf.from_axis_angle([0.2, 1.0, 0.1], 0.2 + 0.3 * k)[:3, :3]
        frames.append(UltrasoundFrame(
            image=img, spacing_mm=(0.3, 0.25), origin_px=(30.0, 0.0), timestamp=float(k),
            probe_pose=Pose(matrix=tf.make(R, [0.4 + 0.002 * k, 0.01 * k, 0.2]),
                            parent="B", child="U")))
    voxel = 0.0009
    vol = compound(frames, voxel_m=voxel, pixel_stride=2)
    sums = np.zeros(vol.data.shape)
    hits = np.zeros(vol.data.shape, dtype=np.int64)
    for f in frames:
        ys, xs = np.mgrid[0:40:2, 0:60:2]
        for x, y in zip(xs.ravel(), ys.ravel(), strict=True):
            value = int(f.image[y, x])
            if value == 0:
                continue
            p = pixels_to_probe(np.array([[x, y]], dtype=float), f.spacing_mm,
                                f.origin_px).astype(np.float32)[0]
            T = f.probe_pose.matrix
            Rv = (T[:3, :3] / voxel).astype(np.float32)
            off = ((T[:3, 3] - vol.origin_m) / voxel).astype(np.float32)
            idx = [int(np.rint(Rv[k, 0] * p[0] + Rv[k, 2] * p[2] + off[k])) for k in range(3)]
            if all(0 <= i < n for i, n in zip(idx, vol.data.shape, strict=True)):
                sums[tuple(idx)] += value
                hits[tuple(idx)] += 1
    assert hits.sum() > 1000
    mean = np.divide(sums, hits, out=np.zeros_like(sums), where=hits > 0)
    assert np.array_equal(vol.hits, hits)
    assert np.array_equal(vol.data, np.clip(np.rint(mean), 0, 255).astype(np.uint8))
