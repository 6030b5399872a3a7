"""The water bath of the simulated world (hardware/sim/water_bath.py), on the world directly with
the default error model (default bend, speckle, noise): a probe face in the water touches no
skin (no contact force), the needle in it does not bend and meets no tissue (no forces), and
the frame is coupled and anechoic (the noise floor only) away from the needle, which shows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.config import SimUltrasoundConfig
from autobiopsy.hardware.sim.ultrasound import SimUltrasound
from autobiopsy.hardware.sim.water_bath import WaterBath, WaterBathConfig
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.imaging import probe_to_pixels
from autobiopsy.kinematics import RobotModel

FACE = (0.51, 0.43, 0.11)  # profiles/sim-calibration.yaml's guide sweep: 10 mm under water
ANGLE = math.radians(35.0)


@pytest.fixture(scope="module")
def world():
    w = SimWorld(WorldConfig(errors="default", calibration={"water_bath": {}}), seed=3)
    target = tf.make(np.diag([1.0, -1.0, -1.0]), FACE)  # beam down, x_U along base x
    q = RobotModel(w.description).ik(target, q0=w.description.home_q, tool=w.tool.T_E_U)
    w.reset_arm(q)
    w.step(20)
    yield w
    w.close()


def test_the_default_bath_is_where_the_profile_sweeps() -> None:
    bath = WaterBath(WaterBathConfig(), floor_z_m=0.0)
    assert bath.contains([FACE, (0.51, 0.43, 0.121), (0.51, 0.30, 0.05)]).tolist() == [
        True, False, False]
    # water's loss at 3.5 MHz: 2.17e-3 dB/(cm MHz^2) x 3.5 MHz, dB/(cm MHz)
    assert WaterBathConfig().attenuation_db_cm_mhz == pytest.approx(0.0076, abs=1e-4)


def test_a_face_in_the_water_touches_no_skin(world: SimWorld) -> None:
    assert world.water_bath is not None
    assert world.water_bath.contains(world.probe_pose_true()[:3, 3])[0]
    st = world.contact_state()
    assert not st.in_contact and not np.any(st.force_b)
    # outside the torso the skin lookup gives the table, below the water
    skin = float(world.phantom.skin_height([FACE[:2]])[0])
    assert skin == pytest.approx(world.phantom.config.table_height_m)


def test_the_needle_does_not_bend_in_water(world: SimWorld) -> None:
    assert world.errors.needle.deflection_per_m == pytest.approx(0.3)  # the default bend
    depth = world.tool.needle_guide.max_depth_m
    world.set_needle(ANGLE, depth)
    try:
        truth = world.needle_truth()
        curve = world.needle_curve()
        g = world.needle.geometry(world.probe_pose_true(), lambda p: np.ones(len(p), bool))
        in_water = world.water_bath.needle_in_water(curve)  # type: ignore[union-attr]
        reaction = world.needle_reaction_b()
    finally:
        world.set_needle(ANGLE, 0.0)
    assert truth is not None and curve is not None and in_water is not None
    straight = truth.base + depth * truth.axis
    assert np.linalg.norm(truth.tip - straight) < 1e-9  # no bend: the tip where it points
    assert np.allclose(truth.base, g.pivot)  # no skin entry: the base stays at the pivot
    # were it all tissue from the pivot on, the default bend would move the tip c*s^2 = 3 mm
    assert np.linalg.norm(g.curve[-1] - straight) > 0.002
    assert world.water_bath.contains(curve).all()  # type: ignore[union-attr]
    assert world.needle_polyline() is None  # nothing in tissue
    assert reaction is None  # no insertion forces
    assert not np.any(world.contact.displacement(curve))  # no tissue motion


def test_the_water_is_anechoic_and_the_needle_shows(world: SimWorld) -> None:
    us = SimUltrasound(SimUltrasoundConfig(), BuildContext(seed=0, slot="ultrasound",
                                                           world=world))
    us.connect()
    world.set_needle(ANGLE, 0.05)
    try:
        image = us.frame().image
        T = world.probe_pose_true()
        needle = world.water_bath.needle_in_water(world.needle_curve())  # type: ignore[union-attr]
        dark = us.simulator.render(world.phantom.tissue, T, needle=needle,
                                   footprint_fn=world.contact.footprint_contact)
        sector = us.simulator.sector_mask
        lines = us.simulator.line_lateral_m
        _, footprint, _ = SimUltrasound._media(world, T)
    finally:
        world.set_needle(ANGLE, 0.0)
        us.close()
    assert needle is not None
    assert footprint(lines).all()  # every scan line coupled by the water
    assert not world.contact.footprint_contact(lines).any()  # no skin under the face
    px = probe_to_pixels(tf.apply(tf.inverse(T), needle))
    d = px[-1] - px[0]
    yy, xx = np.mgrid[0:image.shape[0], 0:image.shape[1]]
    along = ((xx - px[0, 0]) * d[0] + (yy - px[0, 1]) * d[1]) / float(d @ d)
    across = np.abs((xx - px[0, 0]) * d[1] - (yy - px[0, 1]) * d[0]) / float(np.hypot(*d))
    on_needle = sector & (across < 1.5) & (along > 0.05) & (along < 0.95)
    away = sector & (across > 40)
    assert on_needle.sum() > 100 and np.median(image[on_needle]) > 150
    assert np.median(dark[on_needle]) < 40  # uncoupled (no water), the needle is not seen
    # away from the needle the noise floor only (-45 dB of a 50 dB range: ~25 grey), in
    # every column of the sector: no echo above it (tissue's speckle would be ~130)
    cols = [image[:, c][away[:, c]] for c in range(image.shape[1]) if away[:, c].sum() > 50]
    assert max(float(np.mean(c)) for c in cols) < 40.0
    assert 10.0 < float(np.mean(image[away])) < 40.0
