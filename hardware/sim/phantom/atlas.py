"""The generic CT atlas that comes with the simulated patient, and the true liver.

The atlas is the mannequin's smooth body (no seeded bumps) with its height and width scaled by
:class:`~autobiopsy.hardware.sim.phantom.config.AtlasConfig` (or, with ``own_shape``, the
mannequin's own body: a CT of this very phantom), mapped into the atlas frame A by
the similarity ``p_A = s·R·p_M + t``; it carries the skin, the liver (+ spleen) and the landmark
positions. Lengths in metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.hardware.sim.phantom.body import Body, ellipsoid_mesh, grid_mesh, make_body
from autobiopsy.hardware.sim.phantom.config import LANDMARKS, AtlasConfig, PhantomConfig
from autobiopsy.model import Atlas, SurfaceMesh

__all__ = ["atlas_similarity", "build_atlas", "liver_mesh_m"]

FloatArray = NDArray[np.float64]


def liver_mesh_m(config: PhantomConfig, smooth_body: Body
                 ) -> tuple[FloatArray, NDArray[np.int32], FloatArray]:
    """The liver in the mannequin frame M: vertices (N, 3), triangles (M, 3) and centre (3,),
    placed ``liver_center_m`` (depth below the smooth body's skin): an ellipsoid made into a
    wedge, thicker on the patient's right (-x_M)."""
    a, b, depth = config.liver_center_m
    h, _, _ = smooth_body.height(np.array([a]), np.array([b]))
    center = np.array([a, b, h[0] - depth])
    semi = np.asarray(config.liver_semi_axes_m)
    v, t = ellipsoid_mesh(center, semi)
    rel = (v - center) / semi
    v[:, 2] = center[2] + (v[:, 2] - center[2]) * (1.0 - 0.3 * rel[:, 0])
    return v, t, center


def atlas_similarity(config: AtlasConfig) -> FloatArray:
    """``S_A_M`` (4, 4): the similarity mapping mannequin coordinates M into the atlas frame A
    (``p_A = s·R·p_M + t``, ``R`` from URDF roll-pitch-yaw)."""
    S = tf.make(tf.rpy_to_matrix(*config.rotation_rpy_rad), config.translation_m)
    S[:3, :3] *= config.scale
    return S


def build_atlas(config: PhantomConfig, smooth_body: Body, own_body: Body | None = None) -> Atlas:
    """The CT atlas (frame A) of ``config``: skin, liver (the mannequin's, see
    :func:`liver_mesh_m`, on ``smooth_body``), spleen if asked, landmark positions. The skin
    and landmarks are on the generic body, or on ``own_body`` (the mannequin's, bumps and all)
    when ``config.atlas.own_shape`` is set.

    Raises:
        ValueError: ``own_shape`` is set and ``own_body`` is not given.
    """
    ac = config.atlas
    if ac.own_shape:
        if own_body is None:
            raise ValueError("atlas.own_shape needs the mannequin's own body")
        generic = own_body
    else:
        generic = make_body(config, seed=0, bumps=False, height_factor=ac.height_factor,
                            width_factor=ac.width_factor)
    S = atlas_similarity(ac)
    sv, st = grid_mesh(generic, ac.resolution_m, skin_only=True)
    lv, lt, _ = liver_mesh_m(config, smooth_body)
    organs = {"liver": SurfaceMesh(vertices=tf.apply(S, lv), triangles=lt, frame="A")}
    if ac.spleen:
        a, b = 0.10, 0.11
        h, _, _ = generic.height(np.array([a]), np.array([b]))
        pv, pt = ellipsoid_mesh(np.array([a, b, 0.45 * h[0]]), np.array([0.03, 0.055, 0.03]))
        organs["spleen"] = SurfaceMesh(vertices=tf.apply(S, pv), triangles=pt, frame="A")
    keypoints: dict[str, FloatArray] = {}
    for name in LANDMARKS:
        a, b = config.landmarks_m[name]
        h, _, _ = generic.height(np.array([a]), np.array([b]))
        keypoints[name] = tf.apply(S, np.array([a, b, h[0]]))
    return Atlas(skin=SurfaceMesh(vertices=tf.apply(S, sv), triangles=st, frame="A"),
                 organs=organs, keypoints=keypoints, name="sim-generic-atlas")
