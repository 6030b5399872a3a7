"""Contact: ``position`` vs ``impedance`` control on a 200 mm sweep over the phantom whose
planned surface is off the real skin by a seeded error.

The sweep runs along the phantom's long axis (base y) through its centre, with one probe pose
every ``--spacing-mm``. The *planned* surface is the real skin (phantom ground truth, used
here only to build a plan with a known error) moved along the skin normal by a seeded
sinusoid ``e(s) = A·sin(2π s/λ + φ)`` (λ uniform in 80–160 mm, φ uniform; same profile for
both controllers at a seed); A = 2, 4 and 8 mm (``--errors``). e > 0 puts the plan above the
skin. Poses follow the paper: probe z along the inward normal, ``x_U = z_U × y_B``.

Each run builds a fresh simulated world and arm (``SimWorld`` + ``arm: pybullet``, default
error model), places the probe 10 mm above the first pose and touches down on it (set-up, not
measured), then follows the rest of the path with the controller's ``follow()``. Every
control step records the *true* contact force along the probe axis and the true contact flag
(evaluation only; the controllers see the arm's measured, noisy force). Reported per
(controller, error), medians over ``--seeds``:

- force mean ± SD and min–max over the sweep, N;
- out of contact: share of the path (distance travelled along the sweep) without contact, %,
  and the share of poses whose US frame would be taken out of contact;
- tracking error: RMS lateral (tangent-plane) distance of the probe from each planned pose, mm;
- wall time of the sweep, simulated time, real-time factor (sim / wall) and the wall-time ratio
  against ``position`` at the same error (same process);
- CPU time of the sweep (``time.process_time``) per 1 kHz control period, µs: controller +
  simulation, the figure that holds on a shared machine where wall time does not.

A sweep that trips the force limit (``ForceLimitExceeded``, 12 N) is reported as ``aborted``
with the share completed; its statistics cover the part done. A sweep whose touch-down on the
first pose did not reach the skin measured nothing it claims: it is listed on stderr and the
exit status is 1 (any other error raised by a run also ends the script with status 1).

Run:  .venv/bin/python benchmarks/contact.py [--errors 2 4 8] [--seeds 3] [--json out.json]
      [--tiny]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.components import Registry
from autobiopsy.context import BuildContext
from autobiopsy.devices import ArmState
from autobiopsy.errors import ForceLimitExceeded
from autobiopsy.hardware.sim.arm import SimArm, SimArmConfig
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.model import MotionResult, ScanPath

CONTROLLERS = ("position", "impedance")
ERRORS_MM = (2.0, 4.0, 8.0)


class RecordingArm(SimArm):
    """The simulated arm, recording the true axial contact force and contact flag after every
    control step (ground truth, for evaluation)."""

    def __init__(self, config: SimArmConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.recording = False
        self.log: list[tuple[float, float, float, float, bool]] = []  # t, x, y, F, contact

    def _record(self, state: ArmState) -> ArmState:
        if self.recording:
            contact = self.world.contact_state()
            T = state.flange_pose.matrix
            z_u = T[:3, :3] @ self.tool.T_E_U.matrix[:3, 2]
            tip = T[:3, :3] @ self.tool.T_E_U.matrix[:3, 3] + T[:3, 3]
            force = -float(np.dot(contact.force_b, z_u))
            self.log.append((state.time_s, float(tip[0]), float(tip[1]), force,
                             bool(contact.in_contact)))
        return state

    def servo_joint_positions(self, q: np.ndarray) -> ArmState:
        return self._record(super().servo_joint_positions(q))

    def servo_joint_torques(self, tau: np.ndarray) -> ArmState:
        return self._record(super().servo_joint_torques(tau))


def error_profile(seed: int, amplitude_m: float, s: np.ndarray) -> np.ndarray:
    """Seeded surface error e(s) (m) along the sweep arc length ``s`` (m)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 4242]))
    wavelength = rng.uniform(0.080, 0.160)
    phase = rng.uniform(0.0, 2 * np.pi)
    return amplitude_m * np.sin(2 * np.pi * s / wavelength + phase)


def plan_sweep(world: SimWorld, length_m: float, spacing_m: float, amplitude_m: float,
               seed: int) -> tuple[ScanPath, np.ndarray]:
    """The planned path (probe poses on the offset surface) and its arc lengths."""
    cx, cy = world.phantom.config.center_xy_m
    n = round(length_m / spacing_m) + 1
    s = np.linspace(0.0, length_m, n)
    xy = np.stack([np.full(n, cx), cy - length_m / 2 + s], axis=1)
    height = world.phantom.skin_height(xy)
    normal = world.phantom.skin_normal(xy)
    err = error_profile(seed, amplitude_m, s)
    points = np.column_stack([xy, height]) + err[:, None] * normal
    poses = np.stack([tf.make(tf.look_rotation(-nrm), pt) for nrm, pt in
                      zip(normal, points, strict=True)])
    path = ScanPath(poses=poses, sweep=np.zeros(n, dtype=np.int64),
                    index=np.arange(n, dtype=np.int64))
    return path, s


def run_sweep(controller: str, error_mm: float, seed: int, length_m: float,
              spacing_m: float) -> dict[str, Any]:
    """One sweep with a fresh world; returns its figures."""
    world = SimWorld(WorldConfig(), seed=seed)
    try:
        ctx = BuildContext(seed=seed, world=world)
        arm = RecordingArm(SimArmConfig(), ctx.for_slot("arm"))
        arm.connect()
        ctl = Registry().create("controller", controller, ctx.for_slot("controller"))
        path, _ = plan_sweep(world, length_m, spacing_m, error_mm / 1000.0, seed)
        # Set-up (not measured): start 10 mm above the first pose, then touch down on it.
        hover = path.poses[0].copy()
        hover[:3, 3] -= 0.010 * hover[:3, 2]
        world.reset_arm(ctl.robot(arm).ik(hover, world.description.home_q, arm.tool.T_E_U))
        touchdown = ctl.move_to(arm, path.pose(0), contact=True)
        rest = ScanPath(poses=path.poses[1:], sweep=path.sweep[1:], index=path.index[1:])
        results: list[MotionResult] = []
        arm.recording = True
        t_sim0 = world.time_s
        wall0 = time.perf_counter()
        cpu0 = time.process_time()
        aborted = False
        abort_force = None
        try:
            ctl.follow(arm, rest, lambda k, r: results.append(r))
        except ForceLimitExceeded as exc:
            aborted = True
            abort_force = exc.force_n
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        sim = world.time_s - t_sim0
        ctl.release(arm)
        arm.close()
    finally:
        world.close()
    log = np.array([row[:4] for row in arm.log]) if arm.log else np.zeros((0, 4))
    contact = np.array([row[4] for row in arm.log], dtype=bool)
    force = log[:, 3] if len(log) else np.zeros(0)
    # Distance travelled along the sweep per step (base y is the sweep direction).
    dx = np.abs(np.diff(log[:, 2], prepend=log[0, 2])) if len(log) else np.zeros(0)
    travelled = float(dx.sum())
    ooc_path = 100.0 * float(dx[~contact].sum()) / travelled if travelled > 0 else 0.0
    lateral = []
    for k, r in enumerate(results):
        target = rest.poses[k]
        d = r.final_pose.translation - target[:3, 3]
        z = target[:3, 2]
        lateral.append(float(np.linalg.norm(d - (d @ z) * z)))
    frames_ooc = [not r.in_contact for r in results if not r.skipped]
    return {
        "controller": controller,
        "surface_error_mm": error_mm,
        "seed": seed,
        "force_mean_n": float(force.mean()) if len(force) else 0.0,
        "force_sd_n": float(force.std()) if len(force) else 0.0,
        "force_min_n": float(force.min()) if len(force) else 0.0,
        "force_max_n": float(force.max()) if len(force) else 0.0,
        "out_of_contact_pct": ooc_path,
        "out_of_contact_time_pct": 100.0 * float((~contact).mean()) if len(contact) else 0.0,
        "frames_out_of_contact_pct": 100.0 * float(np.mean(frames_ooc)) if frames_ooc else 0.0,
        "tracking_error_mm": 1e3 * float(np.sqrt(np.mean(np.square(lateral)))) if lateral
        else 0.0,
        "wall_s": wall,
        "sim_s": sim,
        "real_time_factor": sim / wall if wall > 0 else 0.0,
        "cpu_s": cpu,
        "cpu_us_per_period": 1e6 * cpu / max(1, round(sim / world.dt)),
        "aborted": aborted,
        "abort_force_n": abort_force,
        "completed_pct": 100.0 * len(results) / len(rest),
        "touchdown_in_contact": bool(touchdown.in_contact),
    }


def _median(rows: list[dict[str, Any]], key: str) -> float:
    return float(statistics.median(float(r[key]) for r in rows))


def summarize(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (controller, error): medians over seeds; wall ratio vs ``position``."""
    keys = ["force_mean_n", "force_sd_n", "force_min_n", "force_max_n", "out_of_contact_pct",
            "out_of_contact_time_pct", "frames_out_of_contact_pct", "tracking_error_mm",
            "wall_s", "sim_s", "real_time_factor", "cpu_s", "cpu_us_per_period",
            "completed_pct"]
    rows = []
    cells = sorted({(r["controller"], r["surface_error_mm"]) for r in runs},
                   key=lambda c: (c[1], CONTROLLERS.index(c[0]) if c[0] in CONTROLLERS else 9))
    for ctl, err in cells:
        group = [r for r in runs if r["controller"] == ctl and r["surface_error_mm"] == err]
        row: dict[str, Any] = {"controller": ctl, "surface_error_mm": err,
                               "seeds": [r["seed"] for r in group]}
        row.update({k: _median(group, k) for k in keys})
        row["aborted_runs"] = sum(bool(r["aborted"]) for r in group)
        rows.append(row)
    for row in rows:
        base = [r for r in rows if r["controller"] == "position"
                and r["surface_error_mm"] == row["surface_error_mm"]]
        row["wall_ratio_vs_position"] = (row["wall_s"] / base[0]["wall_s"]
                                         if base and base[0]["wall_s"] > 0 else None)
    return rows


def print_table(rows: list[dict[str, Any]], seeds: int, length_mm: float) -> None:
    print(f"Contact benchmark: {length_mm:.0f} mm sweep, medians over {seeds} seed(s); "
          "force = true contact force along the probe axis")
    head = (f"{'controller':<10} {'err':>5} {'force N (mean±SD)':>18} {'min–max N':>12} "
            f"{'ooc path%':>9} {'ooc frm%':>8} {'track mm':>8} {'wall s':>7} {'sim s':>6} "
            f"{'RTF':>5} {'wall/pos':>8} {'CPU µs/period':>13} {'done%':>6} {'abort':>5}")
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = r["wall_ratio_vs_position"]
        print(f"{r['controller']:<10} {r['surface_error_mm']:>4.0f}m "
              f"{r['force_mean_n']:>8.2f} ± {r['force_sd_n']:<6.2f}  "
              f"{r['force_min_n']:>5.1f}–{r['force_max_n']:<5.1f} "
              f"{r['out_of_contact_pct']:>9.1f} {r['frames_out_of_contact_pct']:>8.1f} "
              f"{r['tracking_error_mm']:>8.2f} {r['wall_s']:>7.2f} {r['sim_s']:>6.1f} "
              f"{r['real_time_factor']:>5.1f} "
              f"{(f'{ratio:.2f}' if ratio is not None else '-'):>8} "
              f"{r['cpu_us_per_period']:>13.1f} "
              f"{r['completed_pct']:>6.0f} {r['aborted_runs']:>5}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--errors", type=float, nargs="+", default=list(ERRORS_MM),
                    help="surface error amplitudes, mm")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per (controller, error)")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--length-mm", type=float, default=200.0, help="sweep length, mm")
    ap.add_argument("--spacing-mm", type=float, default=2.0, help="pose spacing, mm")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--json", type=Path, help="write one row per (controller, error) here")
    ap.add_argument("--tiny", action="store_true", help="40 mm sweep, ±4 mm, one seed")
    args = ap.parse_args(argv)
    if args.tiny:
        args.errors, args.seeds, args.length_mm = [4.0], 1, 40.0
    runs = []
    for err in args.errors:
        for seed in range(args.seed, args.seed + args.seeds):
            for ctl in args.controllers:
                runs.append(run_sweep(ctl, err, seed, args.length_mm / 1e3,
                                      args.spacing_mm / 1e3))
    rows = summarize(runs)
    print_table(rows, args.seeds, args.length_mm)
    print(f"python {platform.python_version()} on {platform.machine()}, "
          f"command: {' '.join(['benchmarks/contact.py', *sys.argv[1:]])}")
    if args.json:
        for row in rows:
            row["runs"] = [r for r in runs if r["controller"] == row["controller"]
                           and r["surface_error_mm"] == row["surface_error_mm"]]
        args.json.write_text(json.dumps(rows, indent=2))
    bad = [r for r in runs if not r["touchdown_in_contact"]]
    for r in bad:
        print(f"{r['controller']} ±{r['surface_error_mm']:g} mm seed {r['seed']}: the touch-down "
              "did not reach the skin", file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
