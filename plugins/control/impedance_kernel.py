"""The Cartesian impedance law's algebra for one control period, compiled by numba.

Given the arm's dynamics terms at the measured joints (pinocchio's pose, Jacobian, M(q) and
c + g, :meth:`~autobiopsy.kinematics.RobotModel.terms`), :func:`impedance_torque` computes

    τ = Jᵀ (K·e − D·J·(q̇ − q̇_ref)) + (y − Jᵀ W J y) + c + g + M·q̈_ref,
    y = M (k_n (q_n − q) − d_n (q̇ − q̇_ref)),  W = (J Jᵀ + εI)⁻¹,

clipped to the joint torque limits, with ``e`` the twist error (position, rotation vector, B)
that takes the tool pose to the set-point (the law of :mod:`~autobiopsy.plugins.control.
impedance`). As numpy it is ~15 small-array calls (≈ 25-35 µs of the 1 kHz period in
Python); here one pass (≈ 2 µs). The products sum in a different order than BLAS, so the
torques agree with numpy's to rounding, not bit for bit (``tests/control/test_law.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autobiopsy.jit import kernel

__all__ = ["impedance_torque", "rotation_log"]

FloatArray = NDArray[np.float64]

_NEAR_PI = 1e-6  # below this 1 + cos θ, the axis comes from the symmetric part


@kernel
def rotation_log(R: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """The rotation vector ω (3,) with ``exp([ω]×) = R``, |ω| = θ in [0, π], for a rotation
    matrix R (3, 3): θ = atan2(|v|/2, (tr R − 1)/2) with v the vee of R − Rᵀ (accurate for
    small and large angles alike), ω = θ·v/|v|; near θ = π the axis is taken from the
    symmetric part (the column of R + Rᵀ − (tr R − 1)·I of largest norm), signed along v."""
    vx = R[2, 1] - R[1, 2]
    vy = R[0, 2] - R[2, 0]
    vz = R[1, 0] - R[0, 1]
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    s2 = math.sqrt(vx * vx + vy * vy + vz * vz)  # 2 sin θ
    theta = math.atan2(0.5 * s2, c)
    out = np.empty(3)
    if 1.0 + c > _NEAR_PI:
        # θ / (2 sin θ), → 1/2 + θ²/12 as θ → 0
        k = 0.5 + theta * theta / 12.0 if s2 < 1e-8 else theta / s2
        out[0], out[1], out[2] = k * vx, k * vy, k * vz
        return out
    # θ ≈ π: R + Rᵀ = 2 (cos θ I + (1 − cos θ) a aᵀ), so its columns minus 2 cos θ e_i are
    # multiples of a
    best, j = -1.0, 0
    for i in range(3):
        n2 = 0.0
        for r in range(3):
            m = R[r, i] + R[i, r] - (2.0 * c if r == i else 0.0)
            n2 += m * m
        if n2 > best:
            best, j = n2, i
    norm = math.sqrt(best)
    ax = (R[0, j] + R[j, 0] - (2.0 * c if j == 0 else 0.0)) / norm
    ay = (R[1, j] + R[j, 1] - (2.0 * c if j == 1 else 0.0)) / norm
    az = (R[2, j] + R[j, 2] - (2.0 * c if j == 2 else 0.0)) / norm
    if ax * vx + ay * vy + az * vz < 0.0:
        ax, ay, az = -ax, -ay, -az
    out[0], out[1], out[2] = theta * ax, theta * ay, theta * az
    return out


@kernel
def impedance_torque(T: FloatArray, T_sp: FloatArray, J: FloatArray, M: FloatArray,
                     nle: FloatArray, q: FloatArray, dq: FloatArray, dq_ref: FloatArray,
                     ddq_ref: FloatArray, q_null: FloatArray, K: FloatArray, D: FloatArray,
                     W: FloatArray, kn: float, dn: float,
                     tau_max: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """Joint torques (n,) N·m of the impedance law (module docstring).

    Args:
        T: (4, 4) tool pose at ``q`` (B); T_sp: (4, 4) the set-point.
        J: (6, n) tool Jacobian (B axes, linear then angular); M: (n, n) joint inertia;
        nle: (n,) c(q, q̇) + g(q), N·m.
        q, dq: joints (rad) and velocities (rad/s); dq_ref, ddq_ref: the set-point
            trajectory's joint velocity and acceleration (zeros at rest);
        q_null: null-space posture (rad).
        K: (6,) stiffness (N/m, N·m/rad); D: (6, 6) damping; W: (6, 6) (J Jᵀ + εI)⁻¹;
        kn, dn: null-space stiffness and damping (0: no null-space term);
        tau_max: (n,) torque limits, N·m.
    """
    n = q.shape[0]
    e = np.empty(6)
    e[0] = T_sp[0, 3] - T[0, 3]
    e[1] = T_sp[1, 3] - T[1, 3]
    e[2] = T_sp[2, 3] - T[2, 3]
    R = np.empty((3, 3))  # R_sp · Rᵀ
    for r in range(3):
        for c in range(3):
            R[r, c] = T_sp[r, 0] * T[c, 0] + T_sp[r, 1] * T[c, 1] + T_sp[r, 2] * T[c, 2]
    w = rotation_log(R)
    e[3], e[4], e[5] = w[0], w[1], w[2]
    dq_rel = np.empty(n)
    for i in range(n):
        dq_rel[i] = dq[i] - dq_ref[i]
    v = np.zeros(6)  # J (q̇ − q̇_ref)
    for r in range(6):
        acc = 0.0
        for i in range(n):
            acc += J[r, i] * dq_rel[i]
        v[r] = acc
    f = np.empty(6)  # K e − D v
    for r in range(6):
        acc = 0.0
        for c in range(6):
            acc += D[r, c] * v[c]
        f[r] = K[r] * e[r] - acc
    tau = np.empty(n)
    if kn > 0.0:
        u = np.empty(n)
        for i in range(n):
            u[i] = kn * (q_null[i] - q[i]) - dn * dq_rel[i]
        y = np.empty(n)
        for i in range(n):
            acc = 0.0
            for k in range(n):
                acc += M[i, k] * u[k]
            y[i] = acc
        Jy = np.empty(6)
        for r in range(6):
            acc = 0.0
            for i in range(n):
                acc += J[r, i] * y[i]
            Jy[r] = acc
        for r in range(6):  # f − W J y: Jᵀ of it is the task force and the projection
            acc = 0.0
            for c in range(6):
                acc += W[r, c] * Jy[c]
            f[r] -= acc
        for i in range(n):
            tau[i] = y[i]
    else:
        for i in range(n):
            tau[i] = 0.0
    for i in range(n):
        acc = 0.0
        for r in range(6):
            acc += J[r, i] * f[r]
        ff = 0.0
        for k in range(n):
            ff += M[i, k] * ddq_ref[k]
        t = tau[i] + acc + nle[i] + ff
        tau[i] = min(max(t, -tau_max[i]), tau_max[i])
    return tau
