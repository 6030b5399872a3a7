"""Controller: CPU time of the impedance controller's share of a 1 kHz control period, against
the law as its control loop ran it before (the baseline, same process, same states).

The simulated rig (default world and error model, seed 0) runs the impedance controller with
the ``sim-impedance`` settings through a free-space move, a touch-down on the phantom's skin
under the force loop and a hold (as while the needle moves); every period's inputs to the
torque law are recorded. Then, in CPU time (``time.thread_time``: the machine is shared),
alternating ``--repeats`` times:

- ``law/plain``: ``ImpedanceController._torque`` on every recorded period, called as the
  control loop called it at 64f6f8c (zero arrays for a set-point at rest, the tool offset
  looked up every period; the baseline; its damping refresh is today's ``damping_matrix``,
  compared on its own below);
- ``law/loop``: the control loop's ``_Loop.torque`` on the same periods;

each pass starting from the same damping state, and their torques compared bit for bit
(``identical``); ``damping/numpy.linalg`` (the damping as written at 64f6f8c, a copy here) and
``damping/now`` (``damping_matrix``) on every 10th recorded period (one refresh per
``inertia_update_s``; µs per call, compared bit for bit too). Then the whole period of a
hold (law + ``SimArm.servo_joint_torques`` + the force watchdog): ``hold/plain`` with the
loop's law replaced by the plain one, ``hold/loop`` as it runs, alternating holds of
``--hold-s`` seconds on the same arm (µs per period), and the controller's own share (hold
minus the arm's ``servo_joint_torques``, timed inside the same holds, as is the law: inside
the loop, between physics steps, it costs more than replayed on its own). And a needle move's
waits: ``waits/hold`` is 100 waits of 10 ms, each a ``hold()`` (the engine's wiring at
64f6f8c), ``waits/holder`` the same through one ``holder()`` (µs per period, alternating).
Reported: medians over the repeats and the ratios before / now.

Run:  .venv/bin/python benchmarks/controller.py [--repeats 5] [--hold-s 1.0] [--json out.json]
      [--tiny]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.arm import SimArm, SimArmConfig
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.model import Pose
from autobiopsy.plugins.control import impedance
from autobiopsy.plugins.control.impedance import ImpedanceConfig, ImpedanceController

#: sim-impedance's controller settings (profiles/sim-impedance.yaml)
SETTINGS = {"stiffness_trans_n_per_m": 600.0, "damping_ratio": 0.7, "desired_force_n": 5.0}

Period = tuple[Any, ...]  # (loop, q, dq, T_sp, q_null, dq_ref | None, ddq_ref | None)


def _record(ctl: ImpedanceController, arm: SimArm, world: SimWorld,
            hold_s: float) -> list[Period]:
    """Run a free move, a touch-down and a hold; return every period's law inputs."""
    periods: list[Period] = []
    law = impedance._Loop.torque

    def recording(loop: Any, q: Any, dq: Any, T_sp: Any, q_null: Any, dq_ref: Any,
                  ddq_ref: Any) -> Any:
        periods.append((loop, q.copy(), dq.copy(), T_sp.copy(), q_null.copy(),
                        None if dq_ref is None else dq_ref.copy(),
                        None if ddq_ref is None else ddq_ref.copy()))
        return law(loop, q, dq, T_sp, q_null, dq_ref, ddq_ref)

    impedance._Loop.torque = recording  # type: ignore[method-assign]
    try:
        start = arm.probe_pose()
        free = Pose.from_rt(tf.rotx(0.1) @ start.rotation,
                            start.translation + [0.03, -0.02, -0.02], child="U")
        if not ctl.move_to(arm, free, contact=False).reached:
            raise RuntimeError("the free-space move did not reach its target")
        cx, cy = world.phantom.config.center_xy_m
        h, n = world.phantom.skin_height_and_normal(np.array([[cx, cy]]))
        skin = Pose.from_rt(tf.look_rotation(-n[0]), np.array([cx, cy, h[0]]), child="U")
        touched = ctl.move_to(arm, skin, contact=True)
        if not (touched.reached and touched.in_contact):
            raise RuntimeError("the touch-down did not reach the skin")
        ctl.hold(arm, hold_s)
    finally:
        impedance._Loop.torque = law  # type: ignore[method-assign]
    return periods


def _plain(ctl: ImpedanceController) -> Callable[..., Any]:
    """The law as the control loop called it at 64f6f8c."""
    def call(loop: Any, q: Any, dq: Any, T_sp: Any, q_null: Any, dq_ref: Any,
             ddq_ref: Any) -> Any:
        zero = np.zeros(len(loop.tau_max))
        return ctl._torque(loop.robot, q, dq, T_sp, q_null,
                           zero if dq_ref is None else dq_ref,
                           zero if ddq_ref is None else ddq_ref,
                           loop.off, loop.dt, loop.tau_max)
    return call


def _law_pass(ctl: ImpedanceController, law: Callable[..., Any],
              periods: list[Period]) -> tuple[float, list[Any]]:
    """µs per period of ``law`` over the recorded periods, and its torques."""
    ctl._D_age, ctl._D, ctl._W = np.inf, np.zeros((6, 6)), np.eye(6)
    out = []
    t0 = time.thread_time()
    for args in periods:
        out.append(law(*args))
    return 1e6 * (time.thread_time() - t0) / len(periods), out


def _damping_by_numpy_linalg(ctl: ImpedanceController, J: Any, M: Any, dt: float) -> Any:
    """``damping_matrix`` as written at 64f6f8c (numpy.linalg calls)."""
    lam_inv = J @ np.linalg.solve(M, J.T) + 1e-3 * np.eye(6)
    lam = np.linalg.inv(lam_inv)
    w, V = np.linalg.eigh(0.5 * (lam + lam.T))
    lam_sqrt = (V * np.sqrt(np.maximum(w, 0.0))) @ V.T
    ks = ctl._K_sqrt
    D = ctl.config.damping_ratio * (lam_sqrt * ks[None, :] + ks[:, None] * lam_sqrt)
    b = np.einsum("ij,ik,kj->j", J, D, J)
    worst = float(np.max(b * dt / M.diagonal()))
    return D * (0.5 / worst) if worst > 0.5 else D


def _damping_pass(damping: Callable[..., Any], inputs: list[tuple[Any, Any]],
                  dt: float) -> tuple[float, list[Any]]:
    """µs per call of ``damping(J, M, dt)`` over ``inputs``, and its matrices."""
    out = []
    t0 = time.thread_time()
    for J, M in inputs:
        out.append(damping(J, M, dt))
    return 1e6 * (time.thread_time() - t0) / len(inputs), out


def _waits_pass(ctl: ImpedanceController, arm: SimArm, holder: bool) -> float:
    """µs per period of 100 waits of 10 ms: one ``holder()`` or a ``hold()`` each."""
    wait = ctl.holder(arm) if holder else (lambda dt: ctl.hold(arm, dt))
    n = 0
    t0 = time.thread_time()
    for _ in range(100):
        wait(0.01)
        n += 10
    return 1e6 * (time.thread_time() - t0) / n


def _hold_pass(ctl: ImpedanceController, arm: SimArm, hold_s: float,
               law: Callable[..., Any] | None) -> tuple[float, float, float]:
    """µs per period of a hold of ``hold_s`` with ``law`` in the loop (None: as it runs),
    of the arm's ``servo_joint_torques`` and of the law inside it."""
    original = impedance._Loop.torque
    servo = arm.servo_joint_torques
    used = original if law is None else law
    spent = [0.0, 0.0]

    def timed_servo(tau: Any) -> Any:
        t = time.thread_time()
        state = servo(tau)
        spent[0] += time.thread_time() - t
        return state

    def timed_law(*args: Any) -> Any:
        t = time.thread_time()
        tau = used(*args)
        spent[1] += time.thread_time() - t
        return tau

    arm.servo_joint_torques = timed_servo  # type: ignore[method-assign]
    impedance._Loop.torque = timed_law  # type: ignore[method-assign]
    try:
        n = round(hold_s / arm.control_period_s)
        t0 = time.thread_time()
        ctl.hold(arm, hold_s)
        total = time.thread_time() - t0
    finally:
        impedance._Loop.torque = original  # type: ignore[method-assign]
        del arm.servo_joint_torques
    return 1e6 * total / n, 1e6 * spent[0] / n, 1e6 * spent[1] / n


def run(repeats: int, hold_s: float, seed: int = 0) -> dict[str, Any]:
    """Every figure of the benchmark (see the module docstring)."""
    world = SimWorld(WorldConfig(), seed=seed)
    try:
        ctx = BuildContext(seed=seed, world=world)
        arm = SimArm(SimArmConfig(), ctx.for_slot("arm"))
        arm.connect()
        ctl = ImpedanceController(ImpedanceConfig(**SETTINGS), ctx.for_slot("controller"))
        periods = _record(ctl, arm, world, hold_s)
        plain = _plain(ctl)
        fast = impedance._Loop.torque
        times: dict[str, list[float]] = {k: [] for k in
                                         ("law/plain", "law/loop", "damping/numpy.linalg",
                                          "damping/now", "hold/plain", "hold/loop",
                                          "hold/plain arm", "hold/loop arm",
                                          "hold/plain law", "hold/loop law", "waits/hold",
                                          "waits/holder")}
        identical = True
        for _ in range(repeats):
            t_plain, tau_plain = _law_pass(ctl, plain, periods)
            t_fast, tau_fast = _law_pass(ctl, fast, periods)
            identical &= all(np.array_equal(a, b) for a, b in
                             zip(tau_plain, tau_fast, strict=True))
            times["law/plain"].append(t_plain)
            times["law/loop"].append(t_fast)
        dt = arm.control_period_s
        inputs = []
        for p in periods[::10]:
            terms = p[0].robot.update(p[1], p[2], p[0].off)
            inputs.append((terms.jacobian, terms.mass))
        for _ in range(repeats):
            t_old, d_old = _damping_pass(
                lambda J, M, dt: _damping_by_numpy_linalg(ctl, J, M, dt), inputs, dt)
            t_now, d_now = _damping_pass(ctl.damping_matrix, inputs, dt)
            identical &= all(np.array_equal(a, b) for a, b in zip(d_old, d_now, strict=True))
            times["damping/numpy.linalg"].append(t_old)
            times["damping/now"].append(t_now)
        for _ in range(repeats):
            times["waits/hold"].append(_waits_pass(ctl, arm, holder=False))
            times["waits/holder"].append(_waits_pass(ctl, arm, holder=True))
        for _ in range(repeats):
            for name, law in (("hold/plain", plain), ("hold/loop", None)):
                total, in_arm, in_law = _hold_pass(ctl, arm, hold_s, law)
                times[name].append(total)
                times[f"{name} arm"].append(in_arm)
                times[f"{name} law"].append(in_law)
        arm.close()
    finally:
        world.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    own_plain = med["hold/plain"] - med["hold/plain arm"]
    own_loop = med["hold/loop"] - med["hold/loop arm"]
    rows = [
        {"case": "law", "plain_us": med["law/plain"], "loop_us": med["law/loop"],
         "ratio": med["law/plain"] / med["law/loop"]},
        {"case": "damping refresh (per call)", "plain_us": med["damping/numpy.linalg"],
         "loop_us": med["damping/now"],
         "ratio": med["damping/numpy.linalg"] / med["damping/now"]},
        {"case": "needle waits of 10 ms (per period)", "plain_us": med["waits/hold"],
         "loop_us": med["waits/holder"], "ratio": med["waits/hold"] / med["waits/holder"]},
        {"case": "hold period (law + arm + watchdog)", "plain_us": med["hold/plain"],
         "loop_us": med["hold/loop"], "ratio": med["hold/plain"] / med["hold/loop"]},
        {"case": "law inside the hold's periods", "plain_us": med["hold/plain law"],
         "loop_us": med["hold/loop law"],
         "ratio": med["hold/plain law"] / med["hold/loop law"]},
        {"case": "hold period without the arm's servo", "plain_us": own_plain,
         "loop_us": own_loop, "ratio": own_plain / own_loop if own_loop > 0 else None},
    ]
    return {"seed": seed, "repeats": repeats, "hold_s": hold_s, "periods": len(periods),
            "moving_reference": sum(p[5] is not None for p in periods),
            "identical": identical, "rows": rows, "times_us": times,
            "load_average": os.getloadavg()[0], "cpus": os.cpu_count()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--hold-s", type=float, default=1.0)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--tiny", action="store_true", help="2 repeats, 0.2 s holds")
    args = ap.parse_args(argv)
    repeats, hold_s = (2, 0.2) if args.tiny else (args.repeats, args.hold_s)
    data = run(repeats, hold_s)
    print(f"controller: {data['periods']} recorded periods ({data['moving_reference']} with a "
          f"moving set-point), {repeats} repeats, holds of {hold_s} s; load average "
          f"{data['load_average']:.1f} on {data['cpus']} CPUs; CPU µs per period (medians)")
    print("| case | before (64f6f8c's way) µs | now µs | before / now |")
    print("|---|---|---|---|")
    for r in data["rows"]:
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.2f}"
        print(f"| {r['case']} | {r['plain_us']:.1f} | {r['loop_us']:.1f} | {ratio} |")
    print(f"torques and damping identical bit for bit: {data['identical']}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(data, indent=2))
    if not data["identical"]:
        print("FAIL the loop's torques or the damping differ from the plain ones",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
