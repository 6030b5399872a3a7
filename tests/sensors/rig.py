"""Helpers to pose the simulated rig for the sensor tests (IK through the arm's model)."""

from __future__ import annotations

import numpy as np

from autobiopsy import transforms as tf
from autobiopsy.hardware.sim.phantom import PhantomConfig
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.kinematics import RobotModel


def make_world(errors: object = "perfect", seed: int = 0, flat_targets: bool = True) -> SimWorld:
    """A headless world. ``flat_targets``: the foam targets attenuate like the agar around
    them, so their brightness does not fall across them and a bright-pixel centroid measures
    geometry only (the default phantom's targets cast ~18 dB of loss across themselves)."""
    phantom = PhantomConfig()
    if flat_targets:
        phantom = phantom.model_copy(update={"lesion_attenuation": phantom.agar_attenuation})
    return SimWorld(WorldConfig(errors=errors, phantom=phantom), seed=seed)


def place_flange(world: SimWorld, T_B_E: np.ndarray) -> None:
    q = RobotModel(world.description).ik(T_B_E, q0=world.description.home_q)
    world.reset_arm(q)


def place_camera(world: SimWorld, T_B_C: np.ndarray) -> None:
    """Put the NOMINAL camera frame at ``T_B_C``."""
    place_flange(world, T_B_C @ tf.inverse(world.tool.T_E_C.matrix))


def place_probe(world: SimWorld, T_B_U: np.ndarray) -> None:
    """Put the NOMINAL probe frame at ``T_B_U``."""
    place_flange(world, T_B_U @ tf.inverse(world.tool.T_E_U.matrix))


def camera_over_torso(world: SimWorld, height_m: float = 0.42) -> np.ndarray:
    """A camera pose looking straight down at the markers from ``height_m``."""
    centre = np.mean(list(world.phantom.markers.values()), axis=0)
    return tf.make(np.diag([1.0, -1.0, -1.0]), centre + [0.0, -0.02, height_m])


def probe_over(world: SimWorld, point_b: np.ndarray, indent_m: float = 0.005,
               lateral_m: float = 0.0) -> np.ndarray:
    """A probe pose on the skin above ``point_b`` (z along the inward skin normal), the face
    ``indent_m`` below the skin, shifted ``lateral_m`` along its x axis."""
    xy = np.asarray(point_b, dtype=float)[None, :2]
    top = world.phantom.skin_height(xy)[0]
    n = world.phantom.skin_normal(xy)[0]
    R = tf.look_rotation(-n)
    face = np.array([point_b[0], point_b[1], top]) - n * indent_m
    return tf.make(R, face - R[:, 0] * lateral_m)
