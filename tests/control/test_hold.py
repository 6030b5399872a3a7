"""Controller.hold on the simulated rig: a known force on the probe through the needle guide
(the needle model's load, set by hand) moves the impedance-held probe by F/k and the
position-held one hardly at all; the force watchdog stays active during a hold."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy.context import BuildContext
from autobiopsy.errors import ForceLimitExceeded
from autobiopsy.hardware.sim.arm import SimArm
from autobiopsy.hardware.sim.needle import SimNeedleConfig, make_needle_driver
from autobiopsy.hardware.sim.needle_forces import NeedleLoad
from autobiopsy.hardware.sim.world import SimWorld
from autobiopsy.model import MotionResult, Pose
from autobiopsy.plugins.control.impedance import ImpedanceConfig, ImpedanceController
from autobiopsy.plugins.control.position import PositionConfig, PositionController
from autobiopsy.stages import Controller
from tests.control.rig import sim_rig
from tests.sensors.rig import place_probe, probe_over

K_T = 600.0  # the impedance controller's translational stiffness, N/m


@pytest.fixture(scope="module")
def rig():
    yield from sim_rig(5)


def _push(world: SimWorld, force_u: np.ndarray) -> None:
    """A constant force ``force_u`` (N, probe frame U) on the probe at the guide pivot: the
    needle model's load with only (static) friction, which does not relax."""
    f = float(np.linalg.norm(force_u))
    pivot = np.asarray(world.tool.needle_guide.pivot_u, dtype=float)
    d = -np.asarray(force_u, dtype=float) / f  # the probe feels −F·d
    world.needle_forces.load = NeedleLoad(cutting_n=0.0, friction_n=f, puncture_n=0.0,
                                          direction_u=d, pivot_u=pivot, tip_u=pivot,
                                          entry_u=pivot, time_s=world.time_s)


def _free_pose(arm: SimArm) -> Pose:
    start = arm.probe_pose()
    return Pose.from_rt(start.rotation, start.translation + [0.02, 0.0, -0.03], child="U")


class _ThirdParty(Controller):
    """A controller that implements only move_to: it inherits the default hold."""

    def move_to(self, arm, target, *, contact=True) -> MotionResult:  # pragma: no cover
        raise NotImplementedError


@pytest.mark.parametrize("kind", ["impedance", "position", "default"])
def test_held_probe_yields_by_f_over_k_under_impedance_and_not_under_position(rig, kind):
    world, arm, ctx = rig
    if kind == "impedance":
        ctl = ImpedanceController(ImpedanceConfig(stiffness_trans_n_per_m=K_T), ctx)
    else:
        ctl = PositionController(PositionConfig(), ctx)
    world.needle_forces.load = None
    assert ctl.move_to(arm, _free_pose(arm), contact=False).reached
    if kind == "default":
        ctl = _ThirdParty(None, ctx)  # type: ignore[arg-type]
    ctl.hold(arm, 0.3)  # settle at the set-point first
    before = world.probe_pose_true()
    force_u = np.array([3.0, 0.0, 0.0])  # 3 N along the image's lateral axis
    _push(world, force_u)
    try:
        result = ctl.hold(arm, 1.5)
    finally:
        world.needle_forces.load = None
    after = world.probe_pose_true()
    force_b = before[:3, :3] @ force_u
    moved = after[:3, 3] - before[:3, 3]
    along = float(moved @ force_b / np.linalg.norm(force_b))
    assert result.duration_s == pytest.approx(1.5, abs=2e-3)
    assert result.position_error_m == pytest.approx(np.linalg.norm(moved), abs=2e-4)
    if kind == "impedance":
        assert along == pytest.approx(3.0 / K_T, rel=0.15)  # 5 mm
    else:
        assert abs(along) < 0.2e-3  # a stiff servo: well under a tenth of that


@pytest.mark.parametrize("kind", ["impedance", "position", "default"])
def test_the_force_watchdog_stays_active_during_a_hold(rig, kind):
    world, arm, ctx = rig
    ctl: Controller
    if kind == "impedance":
        ctl = ImpedanceController(ImpedanceConfig(), ctx)
    elif kind == "position":
        ctl = PositionController(PositionConfig(), ctx)
    else:
        ctl = _ThirdParty(None, ctx)  # type: ignore[arg-type]
    world.needle_forces.load = None
    # 20 N pushing the probe back along its axis: above the 12 N limit
    _push(world, np.array([0.0, 0.0, -20.0]))
    try:
        with pytest.raises(ForceLimitExceeded):
            ctl.hold(arm, 0.5)
    finally:
        world.needle_forces.load = None


@pytest.mark.parametrize("kind", ["impedance", "position"])
def test_a_real_insertion_moves_the_impedance_held_probe_and_not_the_position_held_one(rig, kind):
    """The needle inserted through the guide (its forces from the model, the engine's
    ``wait=controller.hold`` wiring): under impedance the probe yields by about F/k — between
    the controller's spring alone and the spring with the skin in series — and under
    position it stays put."""
    world, arm, ctx = rig
    world.needle_forces.load = None
    lesion = world.lesions_truth()[0]
    place_probe(world, probe_over(world, lesion.center, indent_m=0.004))
    if kind == "impedance":
        ctl: Controller = ImpedanceController(ImpedanceConfig(stiffness_trans_n_per_m=K_T), ctx)
    else:
        ctl = PositionController(PositionConfig(), ctx)
    ctl.hold(arm, 0.5)  # settle at the set-point here, in contact
    needle = make_needle_driver(SimNeedleConfig(insertion_speed_m_s=0.05,
                                                angle_speed_rad_s=5.0),
                                BuildContext(seed=5, slot="needle_driver", world=world))
    needle.connect()
    needle.home()
    needle.set_angle(0.5, wait=lambda dt: ctl.hold(arm, dt))
    before = world.probe_pose_true()
    needle.insert(0.06, wait=lambda dt: ctl.hold(arm, dt))
    after = world.probe_pose_true()
    reaction = world.needle_reaction_b()
    world.set_needle(0.5, 0.0)  # out at once (the test's clean-up)
    assert reaction is not None
    force = reaction[0]
    moved = after[:3, 3] - before[:3, 3]
    if kind == "position":
        assert np.linalg.norm(moved) < 0.05e-3
        return
    # along the reaction, the probe yields less than against the controller's spring alone
    # (F/k) and more than against the spring and the skin in series (F/(k + k_skin))
    k_skin = world.config.contact.stiffness_n_per_m
    f = float(np.linalg.norm(force))
    along = float(moved @ force) / f
    assert f > 0.3  # a real insertion force
    assert f / (K_T + k_skin) * 0.8 < along < f / K_T
