"""The compiled impedance law (plugins/control/impedance_kernel.py) against pinocchio's log3
and the law written with numpy, on random inputs: the same values to rounding."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from autobiopsy import transforms as tf
from autobiopsy.plugins.control.impedance_kernel import impedance_torque, rotation_log


def _rotations(rng: np.random.Generator) -> list[np.ndarray]:
    out = []
    for _ in range(300):
        axis = rng.normal(size=3)
        out.append(tf.from_axis_angle(axis, rng.uniform(0.0, np.pi))[:3, :3])
    for angle in [0.0, 1e-12, 1e-9, 1e-7, 1e-5, 1e-3, np.pi - 1e-3, np.pi - 1e-5,
                  np.pi - 1e-7, np.pi - 1e-9, np.pi]:
        for _ in range(10):
            out.append(tf.from_axis_angle(rng.normal(size=3), angle)[:3, :3])
    return out


def test_rotation_log_is_pinocchios_log3() -> None:
    rng = np.random.default_rng(0)
    for R in _rotations(rng):
        w = rotation_log(R)
        ref = pin.log3(R)
        theta = np.linalg.norm(ref)
        if theta > np.pi - 1e-6:  # ±π about an axis are the same rotation
            assert np.allclose(tf.from_axis_angle(w, np.linalg.norm(w))[:3, :3], R, atol=1e-6)
            assert np.linalg.norm(w) == pytest.approx(theta, abs=1e-6)
        else:
            assert np.allclose(w, ref, atol=1e-12, rtol=1e-10)


def _numpy_law(T, T_sp, J, M, nle, q, dq, dq_ref, ddq_ref, q_null, K, D, W, kn, dn, tau_max):
    e = np.concatenate([T_sp[:3, 3] - T[:3, 3], pin.log3(T_sp[:3, :3] @ T[:3, :3].T)])
    dq_rel = dq - dq_ref
    tau = J.T @ (K * e - D @ (J @ dq_rel))
    if kn > 0:
        y = M @ (kn * (q_null - q) - dn * dq_rel)
        tau += y - J.T @ (W @ (J @ y))
    tau += nle + M @ ddq_ref
    return np.clip(tau, -tau_max, tau_max)


@pytest.mark.parametrize("kn", [0.0, 4.0])
def test_impedance_torque_is_the_law_with_numpy(kn: float) -> None:
    rng = np.random.default_rng(1)
    clipped = 0
    for _ in range(200):
        T = tf.make(tf.from_axis_angle(rng.normal(size=3), rng.uniform(0, 3))[:3, :3],
                    rng.normal(0, 0.5, 3))
        T_sp = T @ tf.make(tf.from_axis_angle(rng.normal(size=3), rng.uniform(0, 0.3))[:3, :3],
                           rng.normal(0, 0.02, 3))
        J = rng.normal(size=(6, 7))
        A = rng.normal(size=(7, 7))
        M = A @ A.T + np.eye(7)
        B = rng.normal(size=(6, 6))
        D, W = B @ B.T, np.linalg.inv(J @ J.T + 1e-4 * np.eye(6))
        K = np.array([600.0] * 3 + [60.0] * 3)
        args = (T, T_sp, J, M, rng.normal(size=7), rng.normal(size=7), rng.normal(size=7),
                rng.normal(size=7), rng.normal(size=7), rng.normal(size=7), K, D, W, kn,
                2 * np.sqrt(kn), np.full(7, 60.0))
        ref = _numpy_law(*args)
        assert np.allclose(impedance_torque(*args), ref, rtol=1e-12, atol=1e-9)
        clipped += int(np.any(np.abs(ref) == 60.0))
    assert clipped > 10  # the limits were exercised
