"""Penalty contact over the probe face and the compression field."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.hardware.sim.contact import ContactConfig, TissueContact
from autobiopsy.hardware.sim.error_model import ErrorModel, perfect
from autobiopsy.hardware.sim.phantom import Phantom, PhantomConfig


@pytest.fixture(scope="module")
def flat() -> Phantom:
    # no bumps, no navel: a smooth, nearly flat abdomen top at the probe site
    return Phantom(PhantomConfig(bump_count=0, navel_depth_m=0.0), seed=0)


def _probe_at(phantom: Phantom, xy: tuple[float, float], indentation: float) -> np.ndarray:
    """Probe face centre ``indentation`` below the skin, z_U along the inward normal."""
    h, n = phantom.skin_height_and_normal(np.array([xy]))
    z = -n[0]
    R = tf.look_rotation(z)
    p = np.array([xy[0], xy[1], h[0]]) + z * indentation / n[0, 2]
    return tf.make(R, p)


def test_force_is_k_times_indentation(flat: Phantom) -> None:
    contact = TissueContact(flat, errors=perfect(), config=ContactConfig(friction_coefficient=0))
    for d in (0.002, 0.005, 0.008):
        st = contact.step(_probe_at(flat, (0.55, -0.02), d), np.zeros(3), 1e-3)
        assert st.in_contact
        assert st.indentation_m == pytest.approx(d, rel=0.02)
        assert st.normal_force_n == pytest.approx(1200.0 * d, rel=0.05)
        assert np.allclose(st.measured_force_b, st.force_b)  # perfect: no sensor noise
        assert st.force_b[2] > 0  # pushes the probe out of the skin
    st = contact.step(_probe_at(flat, (0.55, -0.02), -0.003), np.zeros(3), 1e-3)
    assert not st.in_contact and np.all(st.force_b == 0)
    assert st.indentation_m == pytest.approx(-0.003, rel=0.05)


def test_damping_and_friction(flat: Phantom) -> None:
    T = _probe_at(flat, (0.55, -0.02), 0.005)
    n = flat.skin_normal(np.array([[0.55, -0.02]]))[0]
    c = TissueContact(flat, errors=perfect(), config=ContactConfig(friction_coefficient=0.0))
    still = c.step(T, np.zeros(3), 1e-3).normal_force_n
    pressing = c.step(T, -0.05 * n, 1e-3).normal_force_n
    leaving = c.step(T, 0.05 * n, 1e-3).normal_force_n
    assert pressing > still > leaving >= 0
    cf = TissueContact(flat, errors=perfect(), config=ContactConfig(friction_coefficient=0.2))
    st = cf.step(T, np.array([0.02, 0.0, 0.0]), 1e-3)
    assert st.force_b[0] < -0.1  # friction opposes sliding along +x


def test_tilted_probe_loses_part_of_the_footprint(flat: Phantom) -> None:
    c = TissueContact(flat, errors=perfect())
    T = _probe_at(flat, (0.55, -0.02), 0.002)
    c.step(T, np.zeros(3), 1e-3)
    lateral = np.linspace(-0.03, 0.03, 13)
    assert c.footprint_contact(lateral).all()
    tilt = T.copy()
    tilt[:3, :3] = T[:3, :3] @ tf.roty(np.deg2rad(10))
    st = c.step(tilt, np.zeros(3), 1e-3)
    fp = c.footprint_contact(lateral)
    assert st.in_contact and fp.any() and not fp.all()
    assert 0 < st.contact_fraction < 1
    c.step(_probe_at(flat, (0.55, -0.02), -0.01), np.zeros(3), 1e-3)
    assert not c.footprint_contact(lateral).any()


def test_displacement_decays_with_depth(flat: Phantom) -> None:
    c = TissueContact(flat, errors=ErrorModel())
    T = _probe_at(flat, (0.55, -0.02), 0.006)
    st = c.step(T, np.zeros(3), 1e-3)
    z = T[:3, 2]
    depths = np.array([0.0, 0.01, 0.03, 0.06, 0.09])
    u = c.displacement(T[:3, 3] + depths[:, None] * z)
    mag = np.linalg.norm(u, axis=1)
    assert mag[0] == pytest.approx(st.mean_indentation_m, rel=1e-6)
    assert np.all(np.diff(mag) < 0)
    assert mag[2] == pytest.approx(mag[0] * np.exp(-1.0), rel=0.05)
    assert np.all(u @ z > 0)  # pushed along the beam, into the body
    # far to the side of the face it fades
    side = c.displacement(T[:3, 3] + 0.03 * z + 0.08 * T[:3, 0])
    assert np.linalg.norm(side) < 0.05 * mag[2]
    # deformed() inverts p - u(p)
    ref = T[:3, 3] + np.outer([0.02, 0.05], z)
    p = c.deformed(ref)
    assert np.allclose(p - c.displacement(p), ref, atol=1e-9)


def test_no_displacement_with_perfect_errors(flat: Phantom) -> None:
    c = TissueContact(flat, errors=perfect())
    T = _probe_at(flat, (0.55, -0.02), 0.006)
    c.step(T, np.zeros(3), 1e-3)
    assert np.all(c.displacement(T[:3, 3] + [[0, 0, -0.03]]) == 0)


def test_force_noise_is_in_the_measurement_only(flat: Phantom) -> None:
    errors = ErrorModel(force_noise_sd_n=0.5)
    c = TissueContact(flat, errors=errors, rng=np.random.default_rng(1))
    T = _probe_at(flat, (0.55, -0.02), 0.004)
    states = [c.step(T, np.zeros(3), 1e-3) for _ in range(200)]
    true = np.array([s.force_b for s in states])
    meas = np.array([s.measured_force_b for s in states])
    assert np.allclose(true, true[0])
    assert np.std(meas - true) == pytest.approx(0.5, rel=0.15)
