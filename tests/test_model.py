"""The data model: typed arrays, poses, JSON round trips."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from autobiopsy import transforms as tf
from autobiopsy.model import (
    Box,
    Detection,
    PointCloud,
    Pose,
    ScanPath,
    SkinPatch,
    TrialReport,
    UltrasoundFrame,
)


def test_array_fields_check_shape_dtype_and_finiteness():
    PointCloud(points=[[0, 0, 0], [1, 2, 3]])
    with pytest.raises(ValidationError, match=r"expected shape \(N, 3\)"):
        PointCloud(points=[[0, 0], [1, 2]])
    with pytest.raises(ValidationError, match="NaN"):
        PointCloud(points=[[0, 0, np.nan]])
    with pytest.raises(ValidationError, match="integer values"):
        Detection(center_px=[1, 2], radius_px=3, score=0.5, pixels=[[1.5, 2.0]])
    with pytest.raises(ValidationError, match="colors has 1 rows for 2 points"):
        PointCloud(points=np.zeros((2, 3)), colors=np.zeros((1, 3), np.uint8))


def test_image_must_be_2d_uint8():
    UltrasoundFrame(image=np.zeros((8, 8), np.uint8))
    with pytest.raises(ValidationError):
        UltrasoundFrame(image=np.zeros((8, 8, 3), np.uint8))


def test_pose_rejects_non_rigid_and_checks_frames():
    with pytest.raises(ValidationError, match="proper rotation"):
        Pose(matrix=np.diag([1.0, 1.0, -1.0, 1.0]))
    T_B_E = Pose.from_rt(tf.rotz(0.3), [0.1, 0.2, 0.3], parent="B", child="E")
    T_E_U = Pose.from_rt(tf.rotx(0.2), [0.0, 0.0, 0.18], parent="E", child="U")
    T_B_U = T_B_E @ T_E_U
    assert (T_B_U.parent, T_B_U.child) == ("B", "U")
    np.testing.assert_allclose(T_B_U.apply([0, 0, 0]), T_B_E.apply([0, 0, 0.18]))
    with pytest.raises(ValueError, match="cannot compose"):
        _ = T_E_U @ T_B_E
    ident = T_B_U @ T_B_U.inverse()
    np.testing.assert_allclose(ident.matrix, np.eye(4), atol=1e-12)


def test_point_cloud_transform_moves_normals():
    cloud = PointCloud(points=[[0, 0, 1.0]], normals=[[0, 0, 1.0]], frame="C")
    T = Pose.from_rt(tf.rotx(np.pi), [1, 0, 0], parent="B", child="C")
    out = cloud.transformed(T)
    assert out.frame == "B"
    np.testing.assert_allclose(out.points, [[1, 0, -1]], atol=1e-12)
    np.testing.assert_allclose(out.normals, [[0, 0, -1]], atol=1e-12)


def test_records_round_trip_through_json():
    path = ScanPath(poses=np.stack([np.eye(4)] * 2), sweep=[0, 0], index=[0, 1])
    back = ScanPath.model_validate_json(path.model_dump_json())
    np.testing.assert_array_equal(back.poses, path.poses)
    report = TrialReport(profile="p", seed=1)
    assert TrialReport.model_validate_json(report.model_dump_json()) == report


def test_box_and_patch_validation():
    box = Box(lower=[0, 0, 0], upper=[1, 1, 1])
    assert bool(box.contains([0.5, 0.5, 0.5])) and not bool(box.contains([2, 0, 0]))
    with pytest.raises(ValidationError):
        Box(lower=[0, 0, 0], upper=[1, -1, 1])
    with pytest.raises(ValidationError, match="at least 3"):
        SkinPatch(organ="liver", points=np.zeros((2, 3)), normals=np.zeros((2, 3)))


def test_look_rotation_follows_the_papers_equation():
    z = np.array([0.1, 0.2, -1.0])
    R = tf.look_rotation(z)
    zn = z / np.linalg.norm(z)
    x = np.cross(zn, [0, 1, 0])
    x /= np.linalg.norm(x)
    np.testing.assert_allclose(R[:, 0], x)
    np.testing.assert_allclose(R[:, 2], zn)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_axis_angle_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = rng.normal(size=3)
        v *= rng.uniform(0.01, 3.1) / np.linalg.norm(v)
        R = tf.from_axis_angle(v, np.linalg.norm(v))
        np.testing.assert_allclose(tf.axis_angle(R), v, atol=1e-8)
