"""Simulation step cost: µs per 1 kHz world + arm step of the simulated rig (no controller).

The probe is pressed 3 mm into the phantom's skin (default world, default error model, IK
from pinocchio) and held there; then each case runs ``--steps`` control steps, timing every
call on its own in CPU time (``time.thread_time_ns``: the machine is shared, wall time counts the
other processes too); the commands are computed outside the timed part:

- ``position/track``: ``SimArm.servo_joint_positions`` along a slow joint-space wobble about the
  pressed pose (a new target every step, as when following a trajectory), in contact;
- ``position/hold``: the same servo with a constant target (settling at a pose), in contact;
- ``torque``: ``SimArm.servo_joint_torques`` with a joint PD + gravity torque, in contact;
- ``position/free``: the position servo 30 mm above the skin (no contact force);
- parts of a step, timed the same way: ``contact.step`` (the tissue model alone, at the
  pressed pose), ``arm.state()`` and ``world.step()`` (physics + contact, no arm checks);
- the servo's ``ArmState`` from one sample: ``record: validated`` (pydantic's validation, what
  ``arm.state()`` returns) against ``record: servo`` (``model_construct`` after the finiteness
  check, what the ``servo_*`` calls return);
- baseline ``stepSimulation``: PyBullet's physics step alone, same world and client; the ratio
  column (step / baseline) holds across machines where absolute times drift.

"RTF bound" is 1000 µs / (µs per step): the real-time factor the simulation alone would allow
at 1 kHz (a controller's own time comes on top).

Run:  .venv/bin/python benchmarks/sim_step.py [--steps 5000] [--json out.json] [--tiny]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.arm import SimArm, SimArmConfig
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.kinematics import RobotModel

GOAL_US = 150.0  # world + arm step budget for a 5x real-time sweep with the controller on top
KP = np.array([600.0, 600.0, 300.0, 300.0, 60.0, 40.0, 20.0])  # joint PD of the torque case
KD = np.array([20.0, 20.0, 10.0, 8.0, 1.5, 1.0, 0.4])


def _rig(seed: int, height_m: float) -> tuple[SimWorld, SimArm, RobotModel, np.ndarray]:
    """A world and a connected arm with the probe ``height_m`` above (< 0: into) the skin
    at the phantom centre, along the normal, settled for 0.3 s."""
    world = SimWorld(WorldConfig(), seed=seed)
    arm = SimArm(SimArmConfig(), BuildContext(seed=seed, world=world).for_slot("arm"))
    arm.connect()
    model = RobotModel(world.description)
    xy = np.array([world.phantom.config.center_xy_m])
    h, n = world.phantom.skin_height_and_normal(xy)
    point = np.array([xy[0, 0], xy[0, 1], h[0]]) + n[0] * height_m
    target = tf.make(tf.look_rotation(-n[0]), point)
    q = model.ik(target, q0=world.description.home_q, tool=world.tool.T_E_U)
    world.reset_arm(q)
    for _ in range(300):
        arm.servo_joint_positions(q)
    return world, arm, model, q


def _time(step: Callable[[int], Any], commands: Callable[[int], Any] | None,
          n: int) -> list[float]:
    """µs of each of ``n`` calls ``step(k)``; ``commands(k)`` runs first, untimed."""
    out = []
    clock = time.thread_time_ns
    for k in range(n):
        if commands is not None:
            commands(k)
        t0 = clock()
        step(k)
        out.append((clock() - t0) / 1e3)
    return out


def run(steps: int, seed: int) -> dict[str, list[float]]:
    """Per-call times (µs) of every case."""
    res: dict[str, list[float]] = {}
    world, arm, model, q0 = _rig(seed, -0.003)
    try:
        if not world.contact_state().in_contact:
            raise RuntimeError("the probe did not reach the skin")
        wobble = np.array([1.0, -0.6, 0.8, 0.5, -0.7, 0.9, 0.4]) * 0.004
        track = [q0 + wobble * np.sin(2 * np.pi * 0.5 * k * world.dt) for k in range(steps)]
        res["position/track"] = _time(lambda k: arm.servo_joint_positions(track[k]), None,
                                      steps)
        res["position/hold"] = _time(lambda k: arm.servo_joint_positions(q0), None, steps)
        tau = np.zeros(7)
        st = [arm.state()]

        def torque_cmd(k: int) -> None:
            s = st[0]
            tau[:] = model.gravity(s.q) + KP * (q0 - s.q) - KD * s.dq

        def torque_step(k: int) -> None:
            st[0] = arm.servo_joint_torques(tau)

        res["torque"] = _time(torque_step, torque_cmd, steps)
        for _ in range(300):  # back under the position servo
            arm.servo_joint_positions(q0)
        T_B_U = world.probe_pose_true()
        v = np.zeros(3)
        res["contact.step"] = _time(lambda k: world.contact.step(T_B_U, v, world.dt, v), None,
                                    steps)
        world.step()  # the contact state at the real pose again
        res["arm.state()"] = _time(lambda k: arm.state(), None, steps)
        res["world.step()"] = _time(lambda k: world.step(), None, steps)
        c = world.client
        res["stepSimulation"] = _time(lambda k: p.stepSimulation(physicsClientId=c), None, steps)
        sample = arm._sample()
        if hasattr(sample, "validated"):  # (absent before the servo's model_construct path)
            res["record: validated"] = _time(lambda k: sample.validated(), None, steps)
            res["record: servo"] = _time(lambda k: sample.record(), None, steps)
    finally:
        arm.close()
        world.close()
    world, arm, model, q0 = _rig(seed, 0.030)
    try:
        if world.contact_state().in_contact:
            raise RuntimeError("the probe should be off the skin")
        track = [q0 + wobble * np.sin(2 * np.pi * 0.5 * k * world.dt) for k in range(steps)]
        res["position/free"] = _time(lambda k: arm.servo_joint_positions(track[k]), None, steps)
    finally:
        arm.close()
        world.close()
    return res


def summarize(res: dict[str, list[float]]) -> list[dict[str, Any]]:
    """Median, p10, p90 (µs), ratio to ``stepSimulation`` and the RTF bound per case."""
    base = statistics.median(res["stepSimulation"])
    rows = []
    for name, t in res.items():
        med = statistics.median(t)
        q = np.percentile(t, [10, 90])
        rows.append({"case": name, "median_us": med, "p10_us": float(q[0]),
                     "p90_us": float(q[1]), "ratio_vs_stepSimulation": med / base,
                     "rtf_bound": 1000.0 / med, "steps": len(t)})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000, help="timed steps per case")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write one row per case here")
    ap.add_argument("--tiny", action="store_true", help="300 steps per case")
    args = ap.parse_args(argv)
    if args.tiny:
        args.steps = 300
    rows = summarize(run(args.steps, args.seed))
    print(f"Simulation step cost: {args.steps} steps per case, probe 3 mm into the skin "
          f"(µs per call; goal: world + arm step < {GOAL_US:.0f} µs)")
    head = (f"{'case':<18} {'median µs':>9} {'p10':>7} {'p90':>7} {'/ physics':>9} "
            f"{'RTF bound':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['case']:<18} {r['median_us']:>9.1f} {r['p10_us']:>7.1f} {r['p90_us']:>7.1f} "
              f"{r['ratio_vs_stepSimulation']:>9.2f} {r['rtf_bound']:>9.1f}")
    print(f"python {platform.python_version()} on {platform.machine()}, "
          f"command: {' '.join(['benchmarks/sim_step.py', *sys.argv[1:]])}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
