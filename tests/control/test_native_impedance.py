"""The impedance controller on an arm with built-in impedance (KUKA-like): it configures the
arm's impedance and streams set-points instead of computing torques."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from autobiopsy.context import BuildContext, SafetyLimits
from autobiopsy.devices import Capability
from autobiopsy.errors import ControlError, ForceLimitExceeded
from autobiopsy.model import Pose
from autobiopsy.plugins.control.impedance import ImpedanceConfig, ImpedanceController
from autobiopsy.plugins.control.position import PositionConfig, PositionController
from tests.control.native_arm import NativeImpedanceArm

SKIN_Z = 0.26
DOWN = np.diag([1.0, -1.0, -1.0])  # probe z down, x_U = +x_B (paper's scan orientation)


def _target(x: float, y: float = 0.0, z: float = SKIN_Z) -> Pose:
    return Pose.from_rt(DOWN, [x, y, z], parent="B", child="U")


def _controller(context: BuildContext | None = None, **params):
    return ImpedanceController(ImpedanceConfig(**params),
                               context or BuildContext(slot="controller"))


def _hover(x: float) -> np.ndarray:
    return _target(x, z=SKIN_Z + 0.035).matrix


def test_native_path_configures_impedance_and_presses_with_desired_force():
    arm = NativeImpedanceArm(skin_z=SKIN_Z, start=_hover(0.52))
    arm.connect()
    ctl = _controller(stiffness_trans_n_per_m=800.0, damping_ratio=0.5, desired_force_n=6.0)
    assert ctl.uses_native_impedance(arm)
    result = ctl.move_to(arm, _target(0.52), contact=True)
    s = arm.settings
    assert s is not None
    assert s.stiffness_trans_n_per_m == 800.0
    assert s.damping_ratio == 0.5
    assert s.load_mass_kg == arm.tool.mass_kg
    assert np.allclose(s.load_com_m, arm.tool.com_e)
    assert arm.calls.count("start_impedance") == 1
    assert "servo_joint_torques" not in arm.calls
    assert arm.setpoints > 100
    assert result.reached and result.in_contact
    assert result.force_n == pytest.approx(6.0, abs=0.5)
    # Next pose along the sweep: no re-configuration, contact kept.
    result = ctl.move_to(arm, _target(0.53), contact=True)
    assert arm.calls.count("start_impedance") == 1
    assert result.out_of_contact_fraction == 0.0
    assert result.force_n == pytest.approx(6.0, abs=0.5)
    ctl.release(arm)
    assert arm.impedance_stopped == 1


def test_native_path_follows_skin_off_the_plan():
    # The real skin is 4 mm higher than planned: the force loop still finds 5 N.
    arm = NativeImpedanceArm(skin_z=SKIN_Z + 0.004, start=_hover(0.50))
    arm.connect()
    ctl = _controller()
    forces = [ctl.move_to(arm, _target(x), contact=True).force_n for x in (0.50, 0.505, 0.51)]
    assert np.allclose(forces, 5.0, atol=0.5)


def test_native_path_stops_on_force_limit():
    arm = NativeImpedanceArm(skin_z=SKIN_Z, start=_hover(0.52))
    arm.connect()
    # A desired force above the safety limit must trip the watchdog during the approach.
    ctl = _controller(BuildContext(slot="controller", safety=SafetyLimits(force_limit_n=3.0)))
    with pytest.raises(ForceLimitExceeded) as info:
        ctl.move_to(arm, _target(0.52), contact=True)
    assert info.value.force_n > 3.0
    assert arm.stopped
    assert arm.calls[-1] == "stop"


def test_torque_capable_arm_is_not_driven_natively():
    arm = NativeImpedanceArm(skin_z=SKIN_Z, torque=True)
    assert arm.has(Capability.JOINT_TORQUE)
    assert not _controller().uses_native_impedance(arm)


def test_arm_without_torque_or_impedance_is_refused():
    arm = NativeImpedanceArm(skin_z=SKIN_Z)
    arm.capabilities = frozenset({Capability.FORCE_SENSING})
    arm.connect()
    with pytest.raises(ControlError):
        _controller().move_to(arm, _target(0.52), contact=True)
    with pytest.raises(ControlError):
        PositionController(PositionConfig(), BuildContext()).move_to(arm, _target(0.52))


def test_stiffness_outside_sunrise_ranges_is_rejected():
    with pytest.raises(ValidationError):
        ImpedanceConfig(stiffness_trans_n_per_m=6000.0)
    with pytest.raises(ValidationError):
        ImpedanceConfig(stiffness_rot_nm_per_rad=301.0)
    with pytest.raises(ValidationError):
        ImpedanceConfig(damping_ratio=0.05)
    with pytest.raises(ValidationError):
        ImpedanceConfig(unknown_gain=1.0)


def test_both_controllers_are_registered():
    from autobiopsy.components import default_registry

    reg = default_registry()
    assert {"position", "impedance"} <= set(reg.names("controller"))
    assert isinstance(reg.create("controller", "impedance", stiffness_trans_n_per_m=900.0),
                      ImpedanceController)
