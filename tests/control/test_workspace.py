"""Poses outside the safety workspace are skipped and reported, never attempted."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy.context import BuildContext, SafetyLimits
from autobiopsy.model import Box, Pose, ScanPath
from autobiopsy.plugins.control.impedance import ImpedanceConfig, ImpedanceController
from autobiopsy.plugins.control.position import PositionConfig, PositionController
from tests.control.native_arm import NativeImpedanceArm

CONTROLLERS = {"position": PositionController, "impedance": ImpedanceController}
CONFIGS = {"position": PositionConfig, "impedance": ImpedanceConfig}

SKIN_Z = 0.26
DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.mark.parametrize("name", ["position", "impedance"])
def test_workspace_violating_waypoint_is_skipped(name):
    box = Box(lower=[0.35, -0.2, 0.0], upper=[0.60, 0.2, 0.6])
    ctx = BuildContext(slot="controller", safety=SafetyLimits(workspace=box))
    ctl = CONTROLLERS[name](CONFIGS[name](), ctx)
    start = Pose.from_rt(DOWN, [0.55, 0.0, SKIN_Z + 0.01]).matrix
    arm = NativeImpedanceArm(skin_z=SKIN_Z, position=True, start=start)
    arm.connect()
    xs = [0.55, 0.56, 0.65, 0.57]  # the third lies beyond the box's x = 0.60
    poses = np.stack([Pose.from_rt(DOWN, [x, 0.0, SKIN_Z]).matrix for x in xs])
    path = ScanPath(poses=poses, sweep=np.zeros(4, dtype=np.int64),
                    index=np.arange(4, dtype=np.int64))
    seen = []
    moves_before = {}

    def at_waypoint(k, result):
        seen.append((k, result))
        moves_before[k] = arm.t

    results = ctl.follow(arm, path, at_waypoint)
    assert [k for k, _ in seen] == [0, 1, 2, 3]
    assert [r.skipped for r in results] == [False, False, True, False]
    skipped = results[2]
    assert not skipped.reached
    assert skipped.duration_s == 0.0
    # The arm did not move for the skipped pose; the reported error is its distance away.
    assert moves_before[2] == moves_before[1]
    assert skipped.position_error_m == pytest.approx(0.09, abs=0.01)
    assert all(r.reached for i, r in enumerate(results) if i != 2)
    # A direct move_to outside the workspace is skipped too.
    direct = ctl.move_to(arm, Pose.from_rt(DOWN, [0.7, 0.0, SKIN_Z]), contact=False)
    assert direct.skipped
