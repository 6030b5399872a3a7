"""Re-aiming the needle from the reached probe pose."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.components import Registry
from autobiopsy.context import BuildContext
from autobiopsy.errors import TargetUnreachable
from autobiopsy.model import NeedlePlan, Pose
from autobiopsy.needle_geometry import aim
from autobiopsy.tool import ToolModel
from tests import fakes


def test_aim_puts_the_tip_on_an_in_plane_target():
    tool = ToolModel()
    probe = Pose.from_rt(tf.rotx(np.pi) @ tf.rotz(0.3), [0.5, 0.1, 0.2], child="U")
    target = probe.apply([0.01, 0.0, 0.06])
    a = aim(target, probe, tool.needle_guide)
    g = tool.needle_guide
    tip_u = g.pivot_u + a.depth_m * g.direction_u(a.angle_rad)
    np.testing.assert_allclose(probe.apply(tip_u), target, atol=1e-12)
    assert a.out_of_plane_m == pytest.approx(0.0, abs=1e-12)
    # the paper's arccos formula between the insertion vector and the probe axis
    v = np.array([0.01, 0.0, 0.06]) - g.pivot_u
    assert a.angle_rad == pytest.approx(np.arccos(v[2] / np.linalg.norm(v)))


def test_aim_reports_the_out_of_plane_part():
    tool = ToolModel()
    probe = Pose.from_rt(tf.rotx(np.pi), [0.5, 0.0, 0.2], child="U")
    a = aim(probe.apply([0.0, 0.002, 0.05]), probe, tool.needle_guide)
    assert a.out_of_plane_m == pytest.approx(0.002)


def test_planner_aim_uses_the_reached_pose_and_checks_limits():
    planner = Registry(plugins=[fakes], autoload=False).create(
        "needle_planner", "fake", BuildContext(slot="needle_planner"))
    tool = ToolModel()
    planned = Pose.from_rt(tf.rotx(np.pi), [0.5, 0.0, 0.2], child="U")
    target = planned.apply([0.0, 0.0, 0.06])
    plan = NeedlePlan(lesion_label=0, probe_pose=planned, target=target,
                      insertion_point=planned.translation, angle_rad=0.5, depth_m=0.08)
    reached = Pose.from_rt(tf.rotx(np.pi), [0.5, 0.0, 0.196], child="U")  # 4 mm deeper
    new = planner.aim(plan, reached, tool)
    assert new.probe_pose == reached
    tip = reached.apply(tool.needle_guide.pivot_u
                        + new.depth_m * tool.needle_guide.direction_u(new.angle_rad))
    np.testing.assert_allclose(tip, target, atol=1e-12)
    too_close = Pose.from_rt(tf.rotx(np.pi), [0.5, 0.0, 0.146], child="U")
    with pytest.raises(TargetUnreachable):
        planner.aim(plan, too_close, tool)
