"""The engine applies a calibrated time offset δ by stamping each frame with the probe pose
the arm had at the frame's time + δ, interpolated in the states the arm records while an
offset is calibrated — not by holding the probe — on the calibration's clock; and it records
nothing without an offset."""

from __future__ import annotations

import logging
import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.calibration.apply import apply, state_track
from autobiopsy.calibration.model import CalibrationFile, CalibrationResult
from autobiopsy.devices import ArmState, Capability
from autobiopsy.engine.rig import Rig
from autobiopsy.engine.steps.scan import acquire
from autobiopsy.errors import CalibrationError
from autobiopsy.model import MotionResult, Pose, UltrasoundFrame
from tests import fakes

SPEED_M_S = 0.1  # the flange slides along x of B
DELTA_S = -0.0405  # between two of the arm's 1 ms states
HOST_SHIFT_S = 1000.0  # the host clock runs this far from the arm's own


class SlidingArm(fakes.FakeArm):
    """Each joint-position servo call is 1 ms of the arm's clock, the flange at
    ``x = SPEED·t``; with ``host``, states also carry a host time far from ``time_s``."""

    capabilities = frozenset({Capability.JOINT_POSITION, Capability.CONTACT_SENSING})

    def __init__(self, host: bool = False) -> None:
        super().__init__(fakes.FakeConfig(), SimpleNamespace(slot="arm"))
        self.host = host
        self.connect()

    def state(self) -> ArmState:
        z = np.zeros(7)
        return ArmState(time_s=self.time_s, q=z, dq=z, tau=z,
                        flange_pose=Pose(matrix=tf.make(np.eye(3), [SPEED_M_S * self.time_s,
                                                                    0.0, 0.5]),
                                         parent="B", child="E"),
                        in_contact=True,
                        host_time_s=self.time_s + HOST_SHIFT_S if self.host else None)

    def servo_joint_positions(self, q: np.ndarray) -> ArmState:
        self.time_s = round(self.time_s + 1e-3, 9)
        return self.state()


class Stamped(fakes.FakeUltrasound):
    """Frames stamped with the arm's time now (and the host time when the arm has one)."""

    def __init__(self, arm: SlidingArm, host: bool | None = None) -> None:
        super().__init__(fakes.FakeConfig(), SimpleNamespace(slot="ultrasound"))
        self.arm, self.host = arm, arm.host if host is None else host
        self.connect()

    def frame(self) -> UltrasoundFrame:
        t = self.arm.time_s
        return UltrasoundFrame(image=np.zeros((8, 8), np.uint8), timestamp=t,
                               host_time_s=t + HOST_SHIFT_S if self.host else None)


class Holder:
    """A controller whose hold servos the arm in place of time (the track records it)."""

    def __init__(self) -> None:
        self.holds: list[float] = []

    def hold(self, arm: SlidingArm, duration_s: float) -> MotionResult:
        self.holds.append(duration_s)
        for _ in range(math.ceil(duration_s / 1e-3 - 1e-9)):
            arm.servo_joint_positions(np.zeros(7))
        return MotionResult(reached=True, final_pose=arm.probe_pose(), position_error_m=0.0)


def _rig(arm: SlidingArm, us: Stamped, controller: Any, delta_s: float,
         host_clock: bool = False) -> Any:
    rig = Rig(slots={"arm": [("sliding", arm)], "ultrasound": [("stamped", us)]})
    if controller is not None:
        rig.slots["controller"] = [("holder", controller)]
    results = {} if delta_s == 0.0 else {"time-offset": CalibrationResult(
        kind="time-offset", time_offset_s=delta_s, extra={"host_clock": float(host_clock)})}
    apply(rig, CalibrationFile(profile="fake", results=results))
    return SimpleNamespace(rig=rig, log=logging.getLogger("test"))


def _move(arm: SlidingArm, seconds: float) -> None:
    for _ in range(round(seconds / 1e-3)):
        arm.servo_joint_positions(np.zeros(7))


def _x(frame: UltrasoundFrame) -> float:
    assert frame.probe_pose is not None
    flange = frame.probe_pose.matrix @ tf.inverse(fakes.ToolModel().T_E_U.matrix)
    return float(flange[0, 3])


@pytest.mark.parametrize("host_clock", [False, True])
def test_a_moving_probe_is_stamped_with_its_pose_delta_ago(host_clock: bool) -> None:
    arm = SlidingArm(host=host_clock)
    holder = Holder()
    ctx = _rig(arm, Stamped(arm), holder, DELTA_S, host_clock=host_clock)
    _move(arm, 0.2)  # the probe slides on while the arm is recorded
    frame, st = acquire(ctx, 3)
    assert st.time_s == pytest.approx(0.2)
    assert _x(frame) == pytest.approx(SPEED_M_S * (0.2 + DELTA_S), abs=1e-9)  # 4 mm back
    assert frame.index == 3 and frame.in_contact is True
    assert holder.holds == []  # nothing waits
    rec = state_track(arm)
    assert rec is not None and rec.host_clock is host_clock
    assert rec.track.newest_s == pytest.approx(0.2 + (HOST_SHIFT_S if host_clock else 0.0))


def test_without_an_offset_nothing_is_recorded_and_the_pose_is_the_arms_now() -> None:
    arm = SlidingArm()
    ctx = _rig(arm, Stamped(arm), Holder(), 0.0)
    assert state_track(arm) is None and "servo_joint_positions" not in arm.__dict__
    _move(arm, 0.1)
    frame, _ = acquire(ctx, 0)
    assert _x(frame) == pytest.approx(SPEED_M_S * 0.1, abs=1e-9)


def test_removing_the_calibration_stops_the_recording() -> None:
    arm = SlidingArm()
    ctx = _rig(arm, Stamped(arm), Holder(), DELTA_S)
    assert state_track(arm) is not None and "state" in arm.__dict__
    apply(ctx.rig, None)
    assert state_track(arm) is None and "state" not in arm.__dict__


def test_a_track_that_does_not_reach_back_holds_once_then_stamps() -> None:
    """The first frame after the recording began: its time + δ precedes every recorded
    state, so the controller holds −δ once (recorded) and a new frame is taken."""
    arm = SlidingArm()
    arm.time_s = 5.0
    holder = Holder()
    ctx = _rig(arm, Stamped(arm), holder, DELTA_S)
    frame, st = acquire(ctx, 0)
    assert holder.holds == [pytest.approx(-DELTA_S)]
    assert st.time_s == pytest.approx(5.041)  # 41 states recorded
    assert _x(frame) == pytest.approx(SPEED_M_S * (5.041 + DELTA_S), abs=1e-9)
    _move(arm, 0.05)
    acquire(ctx, 1)
    assert len(holder.holds) == 1  # covered from then on


def test_without_a_controller_the_nearest_state_is_used_with_a_warning(
        caplog: pytest.LogCaptureFixture) -> None:
    arm = SlidingArm()
    arm.time_s = 5.0
    ctx = _rig(arm, Stamped(arm), None, DELTA_S)
    with caplog.at_level(logging.WARNING):
        frame, _ = acquire(ctx, 0)
    assert _x(frame) == pytest.approx(SPEED_M_S * 5.0, abs=1e-9)
    assert "40.5 ms outside the arm's recorded states" in caplog.text


def test_a_host_clock_calibration_needs_host_times() -> None:
    arm = SlidingArm(host=True)
    ctx = _rig(arm, Stamped(arm, host=False), Holder(), DELTA_S, host_clock=True)
    _move(arm, 0.1)
    with pytest.raises(CalibrationError, match="frames carry no host_time_s"):
        acquire(ctx, 0)
