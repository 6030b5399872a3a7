"""The probe-face penalty of :mod:`~autobiopsy.hardware.sim.contact` as one compiled loop.

:meth:`TissueContact.step <autobiopsy.hardware.sim.contact.TissueContact.step>` runs at
every 1 kHz physics step. Written with numpy, its ~30 small-array calls cost ≈ 40 µs per step,
a fifth of the simulated rig's control period in Python. :func:`face_contact` computes the
same quantities in one pass over the ~27 face samples, compiled by numba (``cache=True``: the
machine code is kept next to this file after the first run). It is the formula of the
contact module's docstring, sample by sample; only the order of the floating-point sums
differs from the numpy version (the results agree to rounding, ~1e-15 relative;
``tests/sim/test_fast_paths.py``).

Inputs are the contact model's fixed tables (homogeneous face samples in U, the map from a
base point to its skin-grid coordinates, the skin lookup's per-cell bilinear coefficients)
and the probe's true pose and velocity; SI units, base frame B.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from autobiopsy.jit import kernel

__all__ = ["OUT_SIZE", "face_contact"]

FloatArray = NDArray[np.float64]

OUT_SIZE = 12
"""Length of :func:`face_contact`'s result: force (3), point (3), centre indentation,
centre normal (3), touching samples, mean indentation."""


@kernel
def face_contact(T: FloatArray, samples_h: FloatArray, to_grid: FloatArray,
                 cells: FloatArray, na: int, nb: int, border_is_table: bool,
                 table_z: float, v: FloatArray, w: FloatArray, k_i: float, d_i: float,
                 mu: float, friction_v: float) -> FloatArray:  # pragma: no cover - compiled
    """Penalty force of the probe face on the skin (see the contact module's docstring).

    Args:
        T: (4, 4) true ``T_B_U``.
        samples_h: (n + 1, 4) homogeneous face samples in U, the face centre last.
        to_grid: (4, 6) ``[x, y, z, 1] ↦ [x, y, z, 1, f_a, f_b]`` (the skin grid map).
        cells: (na·nb, 4, 3) each grid cell's bilinear coefficients of ``[m_x, m_y, z]`` in
            the features ``[1, f_a, f_b, f_a·f_b]``.
        na, nb: grid node counts; border_is_table: the grid's border is the bare table
            (else points off the grid get the table's height and no slope);
        table_z: the table top's height, m.
        v: (3,) face-centre velocity, m/s; w: (3,) angular velocity, rad/s (B).
        k_i, d_i: per-sample stiffness (N/m) and damping (N·s/m).
        mu: Coulomb friction coefficient (0: none); friction_v: its regularising speed, m/s.

    Returns:
        (:data:`OUT_SIZE`,) ``[f_x, f_y, f_z, p_x, p_y, p_z, δ_c, n_x, n_y, n_z, touching,
        δ̄]``: the force on the probe (N, B), where it acts (m, B; the mean of the touching
        samples when no elastic force), the face centre's signed indentation (m) and the skin
        normal there, the number of touching samples, and Σδᵢ over them / n (m).
    """
    n1 = samples_h.shape[0]
    n = n1 - 1
    # G = Tᵀ · to_grid: a face sample s (homogeneous, U) maps to s · G = [p_B, 1, f_a, f_b]
    G = np.empty((4, 6))
    for r in range(4):
        for c in range(6):
            acc = 0.0
            for k in range(4):
                acc += T[k, r] * to_grid[k, c]
            G[r, c] = acc
    hi_a, hi_b = na - 1.0, nb - 1.0
    out = np.zeros(OUT_SIZE)
    tx, ty, tz = T[0, 3], T[1, 3], T[2, 3]
    vx, vy, vz = v[0], v[1], v[2]
    wx, wy, wz = w[0], w[1], w[2]
    # sample velocity v + ω × (p − t) = ω × p + (v − ω × t)
    bx = vx - (wy * tz - wz * ty)
    by = vy - (wz * tx - wx * tz)
    bz = vz - (wx * ty - wy * tx)
    fx = fy = fz = 0.0
    mx = my = mz = total = 0.0
    sx_all = sy_all = sz_all = 0.0
    touching = 0
    delta_sum = 0.0
    for i in range(n1):
        s0, s1, s2, s3 = samples_h[i, 0], samples_h[i, 1], samples_h[i, 2], samples_h[i, 3]
        px = s0 * G[0, 0] + s1 * G[1, 0] + s2 * G[2, 0] + s3 * G[3, 0]
        py = s0 * G[0, 1] + s1 * G[1, 1] + s2 * G[2, 1] + s3 * G[3, 1]
        pz = s0 * G[0, 2] + s1 * G[1, 2] + s2 * G[2, 2] + s3 * G[3, 2]
        fa = s0 * G[0, 4] + s1 * G[1, 4] + s2 * G[2, 4] + s3 * G[3, 4]
        fb = s0 * G[0, 5] + s1 * G[1, 5] + s2 * G[2, 5] + s3 * G[3, 5]
        ca = min(max(fa, 0.0), hi_a)
        cb = min(max(fb, 0.0), hi_b)
        if (fa != ca or fb != cb) and not border_is_table:
            m0, m1, h = 0.0, 0.0, table_z
        else:
            cell = int(ca) + na * int(cb)
            fab = fa * fb
            m0 = (cells[cell, 0, 0] + fa * cells[cell, 1, 0] + fb * cells[cell, 2, 0]
                  + fab * cells[cell, 3, 0])
            m1 = (cells[cell, 0, 1] + fa * cells[cell, 1, 1] + fb * cells[cell, 2, 1]
                  + fab * cells[cell, 3, 1])
            h = (cells[cell, 0, 2] + fa * cells[cell, 1, 2] + fb * cells[cell, 2, 2]
                 + fab * cells[cell, 3, 2])
        e = h - pz  # vertical gap below the skin (> 0: under it)
        si = 1.0 / math.sqrt(m0 * m0 + m1 * m1 + 1.0)
        if i == n:  # the face centre
            out[6] = e * si
            out[7], out[8], out[9] = m0 * si, m1 * si, si
            continue
        if e <= 0.0:
            continue
        touching += 1
        sx_all += px
        sy_all += py
        sz_all += pz
        # mᵢ · vᵢ with vᵢ = ω × pᵢ + b
        ux = wy * pz - wz * py + bx
        uy = wz * px - wx * pz + by
        uz = wx * py - wy * px + bz
        u = m0 * ux + m1 * uy + uz
        f = e * k_i - u * d_i
        if f < 0.0:
            f = 0.0
        f *= si
        fs = f * si
        fx += fs * m0
        fy += fs * m1
        fz += fs
        mx += f * px
        my += f * py
        mz += f * pz
        total += f
        delta_sum += e * si
    out[10] = touching
    if touching == 0:
        out[3], out[4], out[5] = tx, ty, tz
        return out
    if total > 0.0:
        out[3], out[4], out[5] = mx / total, my / total, mz / total
    else:
        out[3], out[4], out[5] = sx_all / touching, sy_all / touching, sz_all / touching
    if mu > 0.0 and total > 0.0:
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        vdot = (vx * fx + vy * fy + vz * fz) / fn
        sx, sy, sz = vx - vdot * fx / fn, vy - vdot * fy / fn, vz - vdot * fz / fn
        scale = mu * fn / math.sqrt(sx * sx + sy * sy + sz * sz + friction_v * friction_v)
        fx, fy, fz = fx - scale * sx, fy - scale * sy, fz - scale * sz
    out[0], out[1], out[2] = fx, fy, fz
    out[11] = delta_sum / n
    return out
