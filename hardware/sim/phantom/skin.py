"""The skin height grid and its one interpolator, :class:`SkinLookup`.

The analytic body (:class:`~autobiopsy.hardware.sim.phantom.body.Body`) is sampled once on a
regular grid of the mannequin frame M (spacing ``PhantomConfig.surface_grid_m``); every skin
query of the simulated rig — the 1 kHz contact model, the skin heights and normals the devices
and tests ask for, the tissue lookup of the ultrasound renderer, the markers and the targets'
depths — is a bilinear interpolation of that grid through :class:`SkinLookup`. Lengths in
metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autobiopsy.hardware.sim.phantom.body import Body, Placement

__all__ = ["SkinLookup", "skin_lookup"]

FloatArray = NDArray[np.float64]

_CHUNK = 20000  # grid nodes evaluated per call of Body.height (bounds the temporaries)


class SkinLookup:
    """Bilinear lookup of the skin over the phantom's height/gradient grid, with few numpy
    calls per query (the contact model's ~30 points cost microseconds).

    The grid nodes hold ``[h, ∂h/∂a, ∂h/∂b]`` in the mannequin frame; here they are turned
    into base-frame channels ``[m_x, m_y, z]`` — ``(m_x, m_y, 1) = (−∂z/∂x, −∂z/∂y, 1)`` the
    unnormalised outward normal, ``z`` the skin height in B — a linear map of the node
    values, so interpolating them is the same as interpolating the grid and rotating.

    A point's fractional grid coordinates ``(f_a, f_b)`` (node units) are affine in its base
    position: ``[f_a, f_b] = [x, y, z, 1] · grid_map``. Each cell stores its bilinear
    polynomial in them, ``c₀ + c₁·f_a + c₂·f_b + c₃·f_a·f_b``, so a query is one gather
    and one product with the features ``[1, f_a, f_b, f_a·f_b]`` (:meth:`at_features`,
    :meth:`height_features` for the height alone).
    Queries outside the grid use the border cell, which is the bare table (checked here; if
    a configuration put body on the border the lookup masks those points to the table).

    Args:
        a0, b0: mannequin coordinates of node (0, 0), m; d: node spacing, m;
        na, nb: node counts along a and b; table: (nb·na, 3) node values, row-major in b.
        R2: (2, 2) rotation of the mannequin frame in B; c2: (2,) its origin in B, m.
        table_height_m: z of the table top in B.

    Attributes:
        grid_map: (4, 2) homogeneous base point → fractional grid coordinates.
        a0, b0, d, na, nb, nodes: the grid as given (``nodes`` is ``table``).
    """

    def __init__(self, a0: float, b0: float, d: float, na: int, nb: int, table: FloatArray,
                 R2: FloatArray, c2: FloatArray, table_height_m: float) -> None:
        self.a0, self.b0, self.d, self.na, self.nb = float(a0), float(b0), float(d), na, nb
        self.nodes = table
        c, s = float(R2[0, 0]), float(R2[1, 0])
        h, ha, hb = table[:, 0], table[:, 1], table[:, 2]
        V = np.column_stack([s * hb - c * ha, -s * ha - c * hb, h + table_height_m])
        V = V.reshape(nb, na, 3)
        # local coefficients (in t = f − cell index, 0..1)
        loc = np.zeros((nb, na, 4, 3))
        v00, v10, v01, v11 = V[:-1, :-1], V[:-1, 1:], V[1:, :-1], V[1:, 1:]
        loc[:-1, :-1, 0] = v00
        loc[:-1, :-1, 1] = v10 - v00
        loc[:-1, :-1, 2] = v01 - v00
        loc[:-1, :-1, 3] = v11 - v10 - v01 + v00
        # the last node column/row (reached by clamping to the border): constant across
        loc[:-1, -1, 0] = V[:-1, -1]
        loc[:-1, -1, 2] = V[1:, -1] - V[:-1, -1]
        loc[-1, :-1, 0] = V[-1, :-1]
        loc[-1, :-1, 1] = V[-1, 1:] - V[-1, :-1]
        loc[-1, -1, 0] = V[-1, -1]
        # in f: t_a = f_a − i, t_b = f_b − j
        i = np.arange(na, dtype=float)[None, :, None]
        j = np.arange(nb, dtype=float)[:, None, None]
        c0, c1, c2_, c3 = (loc[:, :, k] for k in range(4))
        cells = np.empty_like(loc)
        cells[:, :, 0] = c0 - c1 * i - c2_ * j + c3 * i * j
        cells[:, :, 1] = c1 - c3 * j
        cells[:, :, 2] = c2_ - c3 * i
        cells[:, :, 3] = c3
        self._cells = cells.reshape(nb * na, 4, 3)
        # the z channel's four coefficients as flat arrays (height-only queries)
        self._cz = tuple(np.ascontiguousarray(self._cells[:, k, 2]) for k in range(4))
        A = np.array([[c, s], [-s, c]]) / d  # base xy → (f_a, f_b), plus f0
        f0 = -(A @ np.asarray(c2, dtype=float)) - np.array([a0, b0]) / d
        self.grid_map = np.zeros((4, 2))
        self.grid_map[:2] = A.T
        self.grid_map[3] = f0
        self._zero = np.zeros(2)
        self._hi = np.array([na - 1.0, nb - 1.0])
        self._hi_a, self._hi_b = na - 1.0, nb - 1.0
        self._stride = np.array([1, na], dtype=np.intp)
        self._table_z = float(table_height_m)
        border = np.concatenate([table[:na], table[-na:], table[::na], table[na - 1::na]])
        self._border_is_table = not bool(np.any(border))

    # --- features ------------------------------------------------------------------------
    def features(self, xy: FloatArray) -> FloatArray:
        """Features ``[1, f_a, f_b, f_a·f_b]`` (N, 4) of base positions ``xy`` (N, 2), m."""
        F = np.empty((len(xy), 4))
        F[:, 0] = 1.0
        x, y = xy[:, 0], xy[:, 1]  # written out: a (N, 2) @ (2, 2) product is slow in BLAS
        g = self.grid_map
        F[:, 1] = x * g[0, 0] + y * g[1, 0] + g[3, 0]
        F[:, 2] = x * g[0, 1] + y * g[1, 1] + g[3, 1]
        F[:, 3] = F[:, 1] * F[:, 2]
        return F

    # --- the interpolator ------------------------------------------------------------------
    def _cell(self, F: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.bool_] | None]:
        """Cell index of each feature row and, when the border is not the table, the rows
        outside the grid (None otherwise)."""
        fc = np.maximum(F[:, 1:3], self._zero)  # the cell: clamped into the grid
        np.minimum(fc, self._hi, out=fc)
        k = fc.astype(np.intp) @ self._stride
        if self._border_is_table:
            return k, None
        return k, (F[:, 1:3] != fc).any(axis=1)

    def at_features(self, F: FloatArray) -> FloatArray:
        """``[m_x, m_y, z]`` (N, 3) from the features ``F`` (N, 4) ``[1, f_a, f_b, f_a·f_b]``
        of the query points (any strides)."""
        k, out = self._cell(F)
        v = np.vecmat(F, self._cells.take(k, axis=0))
        if out is not None and out.any():
            v[out] = (0.0, 0.0, self._table_z)
        return v

    # --- the tables, for the compiled contact (hardware/sim/contact_kernel.py) ---------------
    @property
    def cells(self) -> FloatArray:
        """(nb·na, 4, 3) each cell's coefficients of ``[m_x, m_y, z]`` in the features
        ``[1, f_a, f_b, f_a·f_b]``, row-major in b (read only by the callers)."""
        return self._cells

    @property
    def table_z(self) -> float:
        """The table top's height in B, m (the skin off the grid)."""
        return self._table_z

    @property
    def border_is_table(self) -> bool:
        """Whether the grid's border nodes are all bare table (so a point off the grid may
        take its border cell's value)."""
        return self._border_is_table

    def height_features(self, F: FloatArray) -> FloatArray:
        """Skin height z in B (N,) from the features ``F`` (N, 4): the ``z`` channel of
        :meth:`at_features` alone."""
        return self._height(F[:, 1], F[:, 2])

    def _height(self, fa: FloatArray, fb: FloatArray) -> FloatArray:
        """``z`` at fractional grid coordinates (N,) ``fa``, ``fb``: the same cell
        polynomials as :meth:`at_features`, gathered one coefficient at a time (for the
        renderer's ~10⁴ points flat gathers beat a gather of rows)."""
        ca = np.clip(fa, 0.0, self._hi[0])
        cb = np.clip(fb, 0.0, self._hi[1])
        k = cb.astype(np.intp)
        k *= self.na
        k += ca.astype(np.intp)
        c0, c1, c2, c3 = self._cz
        z: FloatArray = np.take(c0, k)
        z += fa * np.take(c1, k)
        z += fb * np.take(c2, k)
        z += (fa * fb) * np.take(c3, k)
        if not self._border_is_table:
            out = (fa != ca) | (fb != cb)
            if out.any():
                z[out] = self._table_z
        return z

    def at(self, xy: FloatArray) -> FloatArray:
        """``[m_x, m_y, z]`` (N, 3) at base positions ``xy`` (N, 2): ``(m_x, m_y, 1)`` is the
        unnormalised outward normal, ``z`` the skin height in B."""
        return self.at_features(self.features(xy))

    def height(self, xy: FloatArray) -> FloatArray:
        """Skin height z in B (N,) at base positions ``xy`` (N, 2) (the table outside)."""
        return self.height_features(self.features(xy))

    def height_above_table_m(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """Skin height above the table (N,) at mannequin positions (N,) ``a``, ``b`` (x_M,
        y_M), m (0 outside the body)."""
        inv = 1.0 / self.d
        z = self._height((a - self.a0) * inv, (b - self.b0) * inv)
        z -= self._table_z
        return z


def skin_lookup(body: Body, spacing_m: float, placement: Placement) -> SkinLookup:
    """Sample ``body`` on a grid of ``spacing_m`` covering the torso with a margin of bare
    table, and build its :class:`SkinLookup` for the mannequin placed by ``placement``."""
    d = spacing_m
    lo, hi = body.extent
    w = body.half_width + 0.02
    a0, b0 = -w, lo - 0.01
    na = int(np.ceil(2 * w / d)) + 2
    nb = int(np.ceil((hi - lo + 0.02) / d)) + 2
    A, Bm = np.meshgrid(a0 + d * np.arange(na), b0 + d * np.arange(nb), indexing="xy")
    a, b = A.ravel(), Bm.ravel()
    table = np.empty((len(a), 3))
    for i in range(0, len(a), _CHUNK):
        h, ha, hb = body.height(a[i:i + _CHUNK], b[i:i + _CHUNK])
        table[i:i + _CHUNK] = np.column_stack([h, ha, hb])
    return SkinLookup(a0, b0, d, na, nb, table, placement.R2, placement.c2,
                      placement.table_height_m)
