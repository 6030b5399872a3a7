"""Integration with the simulated rig: capture from the simulated camera, find the markers,
register the world's atlas, cut the liver's skin patch, plan the scan and the needles.

Ground truth (markers, liver, skin, lesions) is read only here, to check the results.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.camera import SimCameraConfig, SimDepthCamera
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.kinematics import RobotModel
from autobiopsy.model import Lesion, Pose, RGBDCapture
from autobiopsy.plugins.needle.ings import IngsConfig, IngsPlanner
from autobiopsy.plugins.planning.multi_sweep import MultiSweepConfig, MultiSweepPlanner
from autobiopsy.plugins.registration.atir import AtirConfig, AtirRegistration
from autobiopsy.plugins.registration.keypoints import ColorMarkerConfig, ColorMarkerDetector
from autobiopsy.plugins.registration.roi import footprint


def _capture(world: SimWorld, height_m: float = 0.42) -> RGBDCapture:
    """Put the nominal camera straight above the markers and capture; stamp the capture as
    the engine does (cloud into B through the arm's flange pose and the nominal T_E^C)."""
    centre = np.mean(list(world.phantom.markers.values()), axis=0)
    T_B_C = tf.make(np.diag([1.0, -1.0, -1.0]), centre + [0.0, -0.02, height_m])
    q = RobotModel(world.description).ik(T_B_C @ tf.inverse(world.tool.T_E_C.matrix),
                                         q0=world.description.home_q)
    world.reset_arm(q)
    cam = SimDepthCamera(SimCameraConfig(), BuildContext(seed=world.seed, slot="camera",
                                                         world=world))
    cam.connect()
    raw = cam.capture()
    cam.close()
    pose = Pose(matrix=world.flange_pose_true() @ world.tool.T_E_C.matrix, parent="B",
                child="C")
    return raw.model_copy(update={"cloud": raw.cloud.transformed(pose), "camera_pose": pose})


@pytest.fixture(scope="module", params=["perfect", "default"])
def rig(request: pytest.FixtureRequest) -> Iterator[tuple[str, SimWorld, RGBDCapture]]:
    world = SimWorld(WorldConfig(errors=request.param), seed=0)
    try:
        yield request.param, world, _capture(world)
    finally:
        world.close()


def test_capture_register_roi_plan_and_needles(rig: tuple[str, SimWorld, RGBDCapture]) -> None:
    errors, world, cap = rig
    perfect = errors == "perfect"
    ctx = BuildContext(seed=0)
    kp = ColorMarkerDetector(ColorMarkerConfig(), ctx).detect(cap)
    for name, marker in world.phantom.markers.items():
        # the disc stands ~1.2 mm proud; default errors add the camera calibration error
        assert np.linalg.norm(kp.positions[name] - marker) < (0.003 if perfect else 0.007)

    atlas = world.atlas()
    stage = AtirRegistration(AtirConfig(), ctx)
    reg = stage.register(cap, kp, atlas)
    liver_true = world.phantom.liver_mesh_b().vertices
    err = reg.map_points(atlas.organs["liver"].vertices).mean(axis=0) - liver_true.mean(axis=0)
    # Along the skin the liver lands where it is (perfect: < 1 mm; default: marker placement
    # and calibration errors). In depth the atlas body is 4 % thinner than the mannequin (its
    # skin lies 7 mm below the patient's when mapped by the true transform), so fitting the
    # skin lifts the atlas liver by about that much: an atlas-vs-patient difference, not a
    # registration error.
    assert np.linalg.norm(err[:2]) < (0.002 if perfect else 0.008)
    assert 0.0 < err[2] < 0.011
    if perfect:
        assert reg.scale == pytest.approx(1.0 / world.phantom.config.atlas.scale, rel=0.01)
    assert reg.fitness > 0.6

    patch = stage.skin_patch(reg, atlas, cap, "liver")
    fp = footprint(liver_true, [0.0, 0.0, 1.0])
    assert np.all(fp.signed_distance(patch.points) > (-0.002 if perfect else -0.01))
    assert footprint(patch.points, [0.0, 0.0, 1.0]).area_m2 > 0.8 * fp.area_m2
    skin_z = world.phantom.skin_height(patch.points[:, :2])
    assert np.all(np.abs(patch.points[:, 2] - skin_z) < (0.002 if perfect else 0.006))

    path = MultiSweepPlanner(MultiSweepConfig(), ctx).plan(patch)
    p = path.poses[:, :3, 3]
    assert np.all(np.abs(p[:, 2] - world.phantom.skin_height(p[:, :2]))
                  < (0.001 if perfect else 0.004))
    n_true = world.phantom.skin_normal(p[:, :2])
    cos = np.einsum("ij,ij->i", path.poses[:, :3, 2], -n_true)
    assert np.all(cos > np.cos(np.deg2rad(3.0 if perfect else 6.0)))
    assert len(set(path.sweep.tolist())) >= 3

    planner = IngsPlanner(IngsConfig(), ctx)
    for true in world.lesions_truth():  # stand-ins for the detected lesions
        lesion = Lesion(label=true.label, centroid=true.center, extent=np.full(3, 0.016),
                        point_count=100, confidence=1.0)
        plan = planner.plan(lesion, patch, world.tool)
        g = world.tool.needle_guide
        pivot = plan.probe_pose.apply(g.pivot_u)
        tip = pivot + plan.depth_m * (plan.probe_pose.rotation @ g.direction_u(plan.angle_rad))
        assert np.linalg.norm(tip - true.center) < 1e-6
        o = plan.probe_pose.translation
        assert abs(o[2] - world.phantom.skin_height(o[None, :2])[0]) < 0.004
