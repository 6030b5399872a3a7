"""What the controllers keep across control periods gives the same periods, bit for bit, on
the simulated rig: the impedance law in its control loop (``_Loop.torque``) against the plain
law (``ImpedanceController._torque``), period by period, over a free-space move, a touch-down
under the force loop and a hold; and a needle insertion held through a controller's
``holder`` (set-up kept across the waits) against one held by a ``hold`` per wait."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.errors import ForceLimitExceeded
from autobiopsy.hardware.sim.arm import SimArm, SimArmConfig
from autobiopsy.hardware.sim.needle import SimNeedleConfig, make_needle_driver
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.model import Pose
from autobiopsy.plugins.control import impedance
from autobiopsy.plugins.control.impedance import ImpedanceConfig, ImpedanceController
from autobiopsy.plugins.control.position import PositionConfig, PositionController
from autobiopsy.stages import Controller
from tests.control.rig import sim_rig
from tests.control.test_hold import _push
from tests.sensors.rig import place_probe, probe_over


@pytest.fixture
def rig():
    yield from sim_rig(3)


def test_the_loop_law_gives_the_plain_laws_torques_bit_for_bit(rig, monkeypatch):
    world, arm, ctx = rig
    ctl = ImpedanceController(ImpedanceConfig(), ctx)
    fast = impedance._Loop.torque
    seen = {"periods": 0, "moving_ref": 0, "at_rest": 0, "refreshes": 0, "mismatch": 0}

    def both(loop, q, dq, T_sp, q_null, dq_ref, ddq_ref):
        before = (ctl._D_age, ctl._D, ctl._W)
        zero = np.zeros(len(q))
        plain = ctl._torque(loop.robot, q, dq, T_sp, q_null,
                            zero if dq_ref is None else dq_ref,
                            zero if ddq_ref is None else ddq_ref,
                            loop.off, loop.dt, loop.tau_max)
        after = (ctl._D_age, ctl._D, ctl._W)
        ctl._D_age, ctl._D, ctl._W = before
        tau = fast(loop, q, dq, T_sp, q_null, dq_ref, ddq_ref)
        same = (np.array_equal(tau, plain) and ctl._D_age == after[0]
                and np.array_equal(ctl._D, after[1]) and np.array_equal(ctl._W, after[2]))
        seen["periods"] += 1
        seen["mismatch"] += not same
        seen["moving_ref" if dq_ref is not None else "at_rest"] += 1
        seen["refreshes"] += ctl._D_age == 0.0
        return tau

    monkeypatch.setattr(impedance._Loop, "torque", both)
    start = arm.probe_pose()
    free = Pose.from_rt(tf.rotx(0.1) @ start.rotation,
                        start.translation + [0.03, -0.02, -0.02], child="U")
    assert ctl.move_to(arm, free, contact=False).reached
    cx, cy = world.phantom.config.center_xy_m
    h, n = world.phantom.skin_height_and_normal(np.array([[cx, cy]]))
    skin = Pose.from_rt(tf.look_rotation(-n[0]), np.array([cx, cy, h[0]]), child="U")
    touched = ctl.move_to(arm, skin, contact=True)
    assert touched.reached and touched.in_contact
    ctl.hold(arm, 0.05)
    ctl.hold(arm, 0.05)  # continues the chain
    assert seen["mismatch"] == 0
    assert seen["moving_ref"] > 500 and seen["at_rest"] > 100 and seen["refreshes"] > 50


def _held_insertion(kind: str, through_holder: bool) -> tuple[np.ndarray, ...]:
    """A fresh rig (seed 5), the probe on the skin over a lesion, a 30 mm insertion and its
    retraction held by the controller; the arm's last state and the number of periods."""
    world = SimWorld(WorldConfig(), seed=5)
    try:
        ctx = BuildContext(seed=5, world=world)
        arm = SimArm(SimArmConfig(), ctx.for_slot("arm"))
        arm.connect()
        place_probe(world, probe_over(world, world.lesions_truth()[0].center, indent_m=0.004))
        c = ctx.for_slot("controller")
        ctl: Controller = (ImpedanceController(ImpedanceConfig(), c) if kind == "impedance"
                           else PositionController(PositionConfig(), c))
        ctl.hold(arm, 0.2)
        needle = make_needle_driver(SimNeedleConfig(insertion_speed_m_s=0.05),
                                    BuildContext(seed=5, slot="needle_driver", world=world))
        needle.connect()
        needle.home()
        calls = [0]

        def wait():
            if through_holder:
                return ctl.holder(arm)  # type: ignore[attr-defined]

            def each(dt: float) -> None:
                calls[0] += 1
                ctl.hold(arm, dt)
            return each

        needle.set_angle(0.5, wait=wait())
        needle.insert(0.03, wait=wait())
        ctl.hold(arm, 0.05)  # a hold between the needle moves
        needle.retract(wait=wait())
        s = arm.state()
        return (np.array([s.time_s]), s.q, s.dq, s.wrench, s.flange_pose.matrix,
                np.array([calls[0]]))
    finally:
        world.close()


@pytest.mark.parametrize("kind", ["impedance", "position"])
def test_a_holder_holds_the_needle_move_as_a_hold_per_wait_does(kind):
    *by_holds, calls = _held_insertion(kind, through_holder=False)
    *by_holder, _ = _held_insertion(kind, through_holder=True)
    assert calls[0] > 100  # hundreds of 10 ms waits
    for a, b in zip(by_holds, by_holder, strict=True):
        assert np.array_equal(a, b)


def _damping_by_numpy_linalg(ctl: ImpedanceController, J, M, dt):
    """The damping as written with numpy.linalg (before its LAPACK calls went direct)."""
    lam = np.linalg.inv(J @ np.linalg.solve(M, J.T) + 1e-3 * np.eye(6))
    w, V = np.linalg.eigh(0.5 * (lam + lam.T))
    lam_sqrt = (V * np.sqrt(np.maximum(w, 0.0))) @ V.T
    ks = ctl._K_sqrt
    D = ctl.config.damping_ratio * (lam_sqrt * ks[None, :] + ks[:, None] * lam_sqrt)
    worst = float(np.max(np.einsum("ij,ik,kj->j", J, D, J) * dt / M.diagonal()))
    return D * (0.5 / worst) if worst > 0.5 else D


def test_the_damping_is_numpy_linalgs_bit_for_bit_and_raises_as_it_does(rig):
    _, arm, ctx = rig
    ctl = ImpedanceController(ImpedanceConfig(), ctx)
    robot, off = ctl.robot(arm), ctl.tool_offset(arm)
    rng = np.random.default_rng(0)
    capped = 0
    for _ in range(40):
        q = rng.uniform(robot.q_min, robot.q_max)
        terms = robot.update(q, np.zeros(7), off)
        for dt in (0.001, 0.02):  # at 20 ms the integration cap scales D down
            D = ctl.damping_matrix(terms.jacobian, terms.mass, dt)
            ref = _damping_by_numpy_linalg(ctl, terms.jacobian, terms.mass, dt)
            assert np.array_equal(D, ref)
            capped += not np.array_equal(D, _damping_by_numpy_linalg(ctl, terms.jacobian,
                                                                     terms.mass, 1e-9))
    assert capped > 10
    with pytest.raises(np.linalg.LinAlgError):
        ctl.damping_matrix(terms.jacobian, np.zeros((7, 7)), 0.001)


@pytest.mark.parametrize("kind", ["impedance", "position"])
def test_the_force_watchdog_stays_active_through_a_holders_kept_loop(rig, kind):
    world, arm, ctx = rig
    ctl = (ImpedanceController(ImpedanceConfig(), ctx) if kind == "impedance"
           else PositionController(PositionConfig(), ctx))
    wait = ctl.holder(arm)
    wait(0.01)  # the first wait is a hold(); the next ones reuse its loop and watchdog
    wait(0.01)
    stops = arm.stats()["stops"]
    _push(world, np.array([0.0, 0.0, -20.0]))  # 20 N back along the probe: above 12 N
    try:
        with pytest.raises(ForceLimitExceeded):
            for _ in range(50):
                wait(0.01)
    finally:
        world.needle_forces.load = None
    assert arm.stats()["stops"] > stops  # the arm was stopped before the raise
