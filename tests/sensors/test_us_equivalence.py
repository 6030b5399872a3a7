"""The fast tissue lookup and frame path give the same images as a plain reference path.

``reference_tissue`` is the straightforward per-call version of ``Phantom.tissue`` (full
height/gradient interpolation, ``np.where`` per field, every agar point tested against every
target); the renderer must produce the same frames with either (at most 1 grey level on
fewer than 0.1 % of pixels), with adaptive sampling on and off, and the device's frame must
equal a direct render of the world's state.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.error_model import ErrorModel, UltrasoundNoise
from autobiopsy.hardware.sim.phantom import Phantom
from autobiopsy.hardware.sim.ultrasound import SimUltrasound, SimUltrasoundConfig
from autobiopsy.hardware.sim.ultrasound_model import BModeSettings, BModeSimulator

from .rig import make_world, place_probe, probe_over


@dataclass
class RefSample:
    label: np.ndarray
    echogenicity: np.ndarray
    attenuation_db_cm_mhz: np.ndarray


def reference_tissue(ph: Phantom, points_b: np.ndarray) -> RefSample:
    """Tissue at points (N, 3) in B, computed the plain way."""
    cfg = ph.config
    P = np.asarray(points_b, dtype=float).reshape(-1, 3)
    a, b = ph._ab(P[:, :2])
    z = P[:, 2] - cfg.table_height_m
    h = ph.skin_height_and_normal(P[:, :2])[0] - cfg.table_height_m  # all three channels
    inside = (h > 1e-6) & (z <= h) & (z >= 0.0)
    label = np.where(inside, 1, 0).astype(np.int16)
    ac, bc = cfg.agar_center_m
    sa, sb = cfg.agar_size_m
    agar = inside & (np.abs(a - ac) <= sa / 2) & (np.abs(b - bc) <= sb / 2) & (
        z >= h - cfg.agar_depth_m)
    label[agar] = 2
    echo = np.where(inside, cfg.tissue_echogenicity, 0.0)
    att = np.where(inside, cfg.tissue_attenuation, cfg.air_attenuation)
    echo[agar] = cfg.agar_echogenicity
    att[agar] = cfg.agar_attenuation
    centres = np.array([les.center for les in ph.lesions]).reshape(-1, 3)
    radii = np.array([les.radius_m for les in ph.lesions])
    for i in np.flatnonzero(agar):
        d2 = ((P[i] - centres) ** 2).sum(axis=1)
        hit = np.flatnonzero(d2 <= radii**2)
        if len(hit):
            label[i] = 10 + hit[0]
            echo[i] = cfg.lesion_echogenicity
            att[i] = cfg.lesion_attenuation
    return RefSample(label, echo.astype(np.float32), att.astype(np.float32))


@pytest.fixture(scope="module")
def phantom() -> Phantom:
    return Phantom(seed=0)


def _poses(ph: Phantom) -> list[np.ndarray]:
    out = []
    for k, (lesion, lateral, tilt) in enumerate(
            [(0, 0.0, 0.0), (0, 0.015, 0.2), (1, -0.01, -0.15), (2, 0.0, 0.35)]):
        c = ph.lesions[lesion % len(ph.lesions)].center
        xy = np.asarray(c, dtype=float)[None, :2]
        n = ph.skin_normal(xy)[0]
        top = ph.skin_height(xy)[0]
        R = tf.look_rotation(-n) @ tf.rotx(tilt)[:3, :3] if tilt else tf.look_rotation(-n)
        out.append(tf.make(R, np.array([c[0], c[1], top]) - n * 0.004 * k
                           + R[:, 0] * lateral))
    return out


def test_tissue_matches_reference(phantom: Phantom) -> None:
    rng = np.random.default_rng(3)
    c = np.array([les.center for les in phantom.lesions])
    near = c[rng.integers(0, len(c), 6000)] + rng.normal(0, 0.012, (6000, 3))
    wide = np.mean(c, axis=0) + rng.uniform(-0.15, 0.15, (6000, 3))
    for pts in (near, wide, near[:500], wide[:3]):
        got, ref = phantom.tissue(pts), reference_tissue(phantom, pts)
        assert got.label.dtype == np.int16 and got.echogenicity.dtype == np.float32
        assert got.attenuation_db_cm_mhz.dtype == np.float32
        np.testing.assert_array_equal(got.label, ref.label)
        np.testing.assert_array_equal(got.echogenicity, ref.echogenicity)
        np.testing.assert_array_equal(got.attenuation_db_cm_mhz, ref.attenuation_db_cm_mhz)
    assert {10, 2, 1, 0} <= set(np.unique(phantom.tissue(near).label).tolist())


def _close(a: np.ndarray, b: np.ndarray) -> None:
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
    assert diff.max() <= 1, f"max grey-level difference {diff.max()}"
    assert np.count_nonzero(diff) < 1e-3 * diff.size


@pytest.mark.parametrize("block", [(4, 4), (1, 1)])
def test_render_matches_reference(phantom: Phantom, block: tuple[int, int]) -> None:
    settings = BModeSettings(uniform_block=block)
    fast = BModeSimulator(noise=UltrasoundNoise(), seed=5, settings=settings)
    ref = BModeSimulator(noise=UltrasoundNoise(), seed=5, settings=settings)
    for T in _poses(phantom):
        a = fast.render(phantom.tissue, T, targets=phantom.lesions)
        b = ref.render(lambda p: reference_tissue(phantom, p), T, targets=phantom.lesions)
        assert np.count_nonzero(b) > 0.3 * b.size  # the probe images tissue
        _close(a, b)


def test_device_frame_matches_direct_render() -> None:
    # The default error model without the frames' latency: a frame stamped now shows the
    # probe where it was ``latency_s`` ago (tests/sim covers that), and this compares the
    # device's frame with a render of the world as it stands.
    errors = ErrorModel().model_copy(
        update={"ultrasound": UltrasoundNoise().model_copy(update={"latency_s": 0.0})})
    world = make_world(errors=errors, flat_targets=False)
    try:
        ph = world.phantom
        us = SimUltrasound(SimUltrasoundConfig(), BuildContext(world=world, slot="ultrasound"))
        us.connect()
        seed = us.simulator.seed
        for k, lateral in enumerate((0.0, 0.01)):
            place_probe(world, probe_over(world, world.lesions_truth()[0].center,
                                          indent_m=0.004 + 0.002 * k, lateral_m=lateral))
            world.step(5)
            assert world.contact_state().in_contact
            ref_sim = BModeSimulator(probe=world.tool_true.probe, noise=world.errors.ultrasound,
                                     seed=seed)
            ref_sim._rng = copy.deepcopy(us.simulator._rng)  # same noise offsets
            contact = world.contact
            expect = ref_sim.render(
                lambda p: reference_tissue(ph, p), np.asarray(world.probe_pose_true()),
                displacement_fn=contact.displacement, footprint_fn=contact.footprint_contact,
                needle=world.needle_truth(), targets=ph.lesions)
            frame = us.frame()
            _close(frame.image, expect)
            assert frame.in_contact
    finally:
        world.close()
