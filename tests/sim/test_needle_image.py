"""The needle in the B-mode image (no PyBullet): the true needle of :class:`NeedlePhysics`
with a chosen guide tilt and deflection, drawn by :class:`BModeSimulator` as the bent
polyline it is, with a specular echo, and gone from the image once the tilt takes it out of
the slice at depth."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.hardware.sim.error_model import NeedleErrors, perfect
from autobiopsy.hardware.sim.needle_physics import NeedlePhysics
from autobiopsy.hardware.sim.ultrasound_model import BModeSimulator
from autobiopsy.imaging import probe_to_pixels
from autobiopsy.tool import NeedleGuideGeometry
from tests.sensors.tissue import SlabTissue, probe_down

SKIN = 0.15
ANGLE = np.deg2rad(30.0)  # guide angle from the probe axis
DEPTH = 0.09  # inserted along the guide


class _Fixed:
    """A stand-in generator: every normal draw is +1 SD, every uniform draw its lower end (the
    guide tilts by exactly ``tilt_sd_rad``; the bend lies in the image plane)."""

    def normal(self, loc: float = 0.0, scale: float = 1.0) -> float:
        return loc + scale

    def uniform(self, low: float = 0.0, high: float = 1.0) -> float:
        return low


@pytest.fixture(scope="module")
def sim() -> BModeSimulator:
    return BModeSimulator(noise=perfect().ultrasound, seed=1)


def _probe() -> np.ndarray:
    return probe_down(0.5, 0.2, SKIN - 0.004)  # face 4 mm into the tissue


def _needle(tilt_deg: float, deflection_per_m: float = 0.0) -> tuple[NeedlePhysics, np.ndarray]:
    """The true needle (and its in-tissue polyline in B) for a guide tilted by ``tilt_deg``."""
    errors = NeedleErrors(tilt_sd_rad=float(np.deg2rad(tilt_deg)), angle_offset_sd_rad=0.0,
                          angle_sd_rad=0.0, deflection_per_m=deflection_per_m)
    physics = NeedlePhysics(NeedleGuideGeometry(), errors, lambda stream: _Fixed())  # type: ignore[arg-type, return-value]
    physics.set(ANGLE, DEPTH)
    g = physics.geometry(_probe(), lambda p: p[:, 2] < SKIN, samples=61)
    s_entry = DEPTH - g.depth_in_tissue_m
    ss = np.linspace(0.0, DEPTH, 61)
    entry = g.pivot + s_entry * g.direction
    return physics, np.vstack([entry, g.curve[ss > s_entry]])


def _pixels(points_b: np.ndarray) -> np.ndarray:
    return probe_to_pixels(tf.apply(tf.inverse(_probe()), points_b)).round().astype(int)


def _echo(sim: BModeSimulator, needle: np.ndarray | None, points_b: np.ndarray) -> float:
    """Mean grey-level gain over the image pixels of ``points_b`` (in-plane projections)."""
    tissue = SlabTissue(SKIN)
    plain = sim.render(tissue, _probe()).astype(float)
    img = sim.render(tissue, _probe(), needle=needle).astype(float)
    xs, ys = _pixels(points_b).T
    return float((img[ys, xs] - plain[ys, xs]).mean())


def test_a_tilt_of_a_few_degrees_takes_the_needle_out_of_the_slice_at_depth(sim):
    _, straight = _needle(0.0)
    deep = straight[-8:-1]  # the last ~10 mm before the tip, 55–70 mm below the face
    depth_u = tf.apply(tf.inverse(_probe()), deep)[:, 2]
    assert depth_u.min() > 0.055
    # the slice there: the elevation beam is 2–3 mm wide (FWHM)
    assert 0.0015 < float(sim.elevation_fwhm_m(depth_u.mean())) < 0.003
    gains = {}
    for tilt in (0.0, 0.5, 1.0, 3.0):
        physics, line = _needle(tilt)
        offset = tf.apply(tf.inverse(_probe()), line)[-4, 1]
        assert abs(offset) == pytest.approx(np.sin(np.deg2rad(tilt)) * (DEPTH - 0.01), rel=0.1,
                                            abs=1e-4)  # the needle is where the tilt puts it
        assert physics.tilt_rad == pytest.approx(np.deg2rad(tilt))
        gains[tilt] = _echo(sim, line, deep)
    assert gains[0.0] > 40  # bright in the plane
    assert gains[0.5] > 0.6 * gains[0.0]  # 0.5° (0.7 mm out at depth): still in the slice
    assert gains[1.0] < gains[0.5]
    assert gains[3.0] < 2  # 3°: 4 mm out of a 2–3 mm slice, gone


def test_the_needle_is_drawn_along_its_bent_shape_not_its_chord(sim):
    _, bent = _needle(0.0, deflection_per_m=3.0)  # c·s²: about 15 mm off at the tip
    chord = np.linspace(bent[0], bent[-1], 20)
    off = np.linalg.norm(bent[len(bent) * 2 // 3] - chord[13])
    assert off > 0.002  # the curve bows away from its chord
    along_curve = _echo(sim, bent, bent[len(bent) // 2: -2])
    # the chord's middle third lies more than a needle width from the curve
    along_chord = _echo(sim, bent, chord[8:13])
    assert along_curve > 30
    assert along_chord < 0.3 * along_curve


def test_the_echo_is_strongest_where_the_beam_meets_the_needle_at_right_angles(sim):
    probe = _probe()
    depth = 0.05

    def segment(angle_from_beam_deg: float) -> np.ndarray:
        # a 16 mm needle piece centred on the middle scan line at 50 mm, at the given angle
        # to the beam there (90°: perpendicular)
        a = np.deg2rad(angle_from_beam_deg)
        c = np.array([0.0, 0.0, depth])
        t = np.array([np.sin(a), 0.0, np.cos(a)])
        return tf.apply(probe, c + np.outer(np.linspace(-0.008, 0.008, 9), t))

    perpendicular = _echo(sim, segment(90.0), segment(90.0)[2:-2])
    oblique = _echo(sim, segment(40.0), segment(40.0)[2:-2])
    # amplitude 1 vs the diffuse 0.5 of the perpendicular echo: 6 dB, ~30 grey levels of 50 dB
    assert perpendicular - oblique > 15
    assert oblique > 20  # still visible
