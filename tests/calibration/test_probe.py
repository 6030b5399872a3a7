"""Probe calibration: the bead is found in a rendered B-mode frame within 1 mm, the
slice centre of an elevation sweep is where its half-maximum edges are symmetric, and the
point-target solver recovers seeded injected T_E^U errors (and zero) from views rotated
about the bead."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.calibration_targets import BeadConfig, with_bead
from autobiopsy.hardware.sim.error_model import Calibration, ErrorModel
from autobiopsy.hardware.sim.phantom import Phantom, PhantomConfig
from autobiopsy.hardware.sim.ultrasound_model import BModeSimulator
from autobiopsy.hardware.sim.world import perturb
from autobiopsy.imaging import pixels_to_probe, probe_to_pixels
from autobiopsy.model import UltrasoundFrame
from autobiopsy.plugins.calibration.common import rotation_deg
from autobiopsy.plugins.calibration.config import ProbeConfig
from autobiopsy.plugins.calibration.probe import (
    BeadView,
    ProbeCalibrator,
    find_bead,
    outlier_views,
    slice_centre,
    solve_point_target,
)
from autobiopsy.tool import ToolModel


@pytest.fixture(scope="module")
def scanner() -> tuple[BModeSimulator, object, BeadConfig]:
    phantom = Phantom(PhantomConfig(center_xy_m=(0.66, 0.0)), seed=7)
    bead = BeadConfig()
    return (BModeSimulator(noise=ErrorModel().ultrasound, seed=3),
            with_bead(phantom.tissue, bead), bead)


def _coupled(lateral_u: np.ndarray) -> np.ndarray:
    """Every face position on the skin (what the contact model gives a probe pressed on)."""
    return np.ones(len(lateral_u), dtype=bool)


def _bead_error_mm(sim: BModeSimulator, tissue, bead: BeadConfig, offset_u: np.ndarray,
                   rock_rad: float) -> np.ndarray:
    """(lateral, axial) mm of the detected bead from its true projection, the bead at
    ``offset_u`` (x lateral, y elevation, z depth; m) in U of a probe rocked by ``rock_rad``."""
    b = np.asarray(bead.position_m)
    R = np.diag([1.0, -1.0, -1.0]) @ tf.roty(rock_rad)
    T_B_U = tf.make(R, b - R @ offset_u)
    points = [bead.sphere()] if bead.render == "point" else []
    image = sim.render(tissue, T_B_U, footprint_fn=_coupled, targets=[bead.sphere()],
                       points=points)
    frame = UltrasoundFrame(image=image, spacing_mm=(0.2, 0.2), origin_px=(256.0, 0.0))
    truth = tf.apply(tf.inverse(T_B_U), b[None, :])[0]
    found = find_bead(frame, probe_to_pixels(truth[None, :])[0] + 4.0, 40, 2.0)
    assert not isinstance(found, str), found
    q = pixels_to_probe(found[0][None, :], (0.2, 0.2), (256.0, 0.0))[0]
    return np.asarray((q - truth)[[0, 2]] * 1e3)


@pytest.mark.parametrize("lateral_m,elevation_m,rock_rad",
                         [(0.0, 0.0, 0.0), (0.02, 0.0007, 0.0), (-0.02, -0.001, 0.3)])
def test_point_bead_found_within_a_fifth_of_a_millimetre(scanner, lateral_m: float,
                                                         elevation_m: float, rock_rad: float):
    sim, tissue, bead = scanner
    err = _bead_error_mm(sim, tissue, bead, np.array([lateral_m, elevation_m, 0.024]), rock_rad)
    assert np.all(np.abs(err) < 0.2), err


def test_a_speckle_bead_wanders_a_point_bead_does_not(scanner):
    """The cause of the probe calibration's error before point reflectors: a bead painted
    into the speckle is found up to millimetres off, frame to frame; the PSF of a point is
    not."""
    sim, _, _ = scanner
    phantom = Phantom(PhantomConfig(center_xy_m=(0.66, 0.0)), seed=7)
    speckle = BeadConfig(render="speckle")
    point = BeadConfig()
    offsets = [np.array([0.0037 * k - 0.013, 0.0002 * k - 0.0008, 0.024 + 0.0003 * k])
               for k in range(8)]
    e_speckle = np.array([_bead_error_mm(sim, with_bead(phantom.tissue, speckle), speckle, o,
                                         0.0) for o in offsets])
    e_point = np.array([_bead_error_mm(sim, phantom.tissue, point, o, 0.0) for o in offsets])
    rms = [float(np.sqrt(np.mean(e[:, 0] ** 2))) for e in (e_speckle, e_point)]
    assert rms[0] > 0.3 and rms[1] < 0.1, rms


def test_a_point_bead_fades_with_the_elevation_beam(scanner):
    """A sweep across the point bead: brightest where the slice is centred on it, and the
    fit to its flanks centres the slice on it within 0.2 mm (0.16 mm here, 0.08 mm RMS over
    six such sweeps)."""
    sim, tissue, bead = scanner
    b = np.asarray(bead.position_m)
    R = np.diag([1.0, -1.0, -1.0])
    ys = np.linspace(-0.004, 0.004, 17)
    heights = []
    for y in ys:
        T_B_U = tf.make(R, b - R @ np.array([0.005, 0.0007 - y, 0.025]))
        image = sim.render(tissue, T_B_U, footprint_fn=_coupled, targets=[bead.sphere()],
                           points=[bead.sphere()])
        frame = UltrasoundFrame(image=image, spacing_mm=(0.2, 0.2), origin_px=(256.0, 0.0))
        found = find_bead(frame, np.array([281.0, 125.0]), 30, 2.0)
        heights.append(0.0 if isinstance(found, str) else found[1])
    h = np.array(heights)
    assert h.max() > 90 and h[0] == 0.0 and h[-1] == 0.0  # gone 4 mm off the slice
    assert h[8:11].min() > h[[4, 5, 14]].max()  # brightest with the slice on the bead
    centre = slice_centre(ys, h)
    assert not isinstance(centre, str)
    assert centre == pytest.approx(0.0007, abs=2e-4)


def test_no_bead_in_a_frame_of_speckle_only(scanner):
    sim, tissue, bead = scanner
    b = np.asarray(bead.position_m) + [0.0, 0.01, 0.0]  # the slice 10 mm off the bead
    R = np.diag([1.0, -1.0, -1.0])
    image = sim.render(tissue, tf.make(R, b - R @ [0.0, 0.0, 0.024]), footprint_fn=_coupled,
                       targets=[bead.sphere()], points=[bead.sphere()])
    frame = UltrasoundFrame(image=image, spacing_mm=(0.2, 0.2), origin_px=(256.0, 0.0))
    assert isinstance(find_bead(frame, np.array([256.0, 125.0]), 60, 3.0), str)


def test_slice_centre_is_the_midpoint_of_the_half_maximum_edges():
    ys = np.linspace(-0.004, 0.004, 17)
    heights = np.where(np.abs(ys - 0.0007) <= 0.0022, 150.0, 0.0)  # a plateau, any shape
    heights[8] = 120.0  # speckle within it does not move the edges
    assert slice_centre(ys, heights) == pytest.approx(0.0007, abs=2.5e-4)
    assert isinstance(slice_centre(ys, np.full(17, 140.0)), str)  # no edge in the sweep


def _views(T_E_U: np.ndarray, seed: int, noise_m: float) -> list[BeadView]:
    """The calibrator's view poses around a bead, flange poses from the NOMINAL tool, the
    bead seen through the TRUE one (plus measurement noise)."""
    rng = np.random.default_rng(seed)
    cfg = ProbeConfig()
    cal = ProbeCalibrator(cfg, BuildContext(slot="calibration"))
    nominal = ToolModel().T_E_U.matrix
    out = []
    for k, view in enumerate(cal.rotations()):
        i = k % len(cfg.beads_m)
        bead = np.asarray(cfg.beads_m[i])
        T_B_E = cal.view_pose(bead, view, cfg.depths_m[i]) @ tf.inverse(nominal)
        q = tf.apply(tf.inverse(T_B_E @ T_E_U), bead[None, :])[0]
        out.append(BeadView(T_B_E=T_B_E, q_u=q + rng.normal(0.0, noise_m, 3), bead=i))
    return out


@pytest.mark.parametrize("seed,sd", [(0, 0.0), (1, 1.0), (2, 1.0), (3, 2.0)])
def test_solver_recovers_injected_error(seed: int, sd: float):
    nominal = ToolModel().T_E_U.matrix
    true = perturb(nominal, Calibration(translation_sd_m=0.001 * sd,
                                        rotation_sd_rad=0.003 * sd),
                   np.random.default_rng(seed))
    # 0.05 mm per axis: what the sweeps measure on the simulated rig (0.1 mm gives a
    # rotation standard deviation of ~0.25 deg for these poses, too close to the target)
    T_E_U, bead, rms = solve_point_target(_views(true, seed, 5e-5), nominal)
    assert np.linalg.norm(T_E_U[:3, 3] - true[:3, 3]) < 1e-3
    assert rotation_deg(T_E_U, true) < 0.3
    assert np.linalg.norm(bead - np.asarray(ProbeConfig().beads_m)) < 1e-3 and rms < 3e-4


def test_a_view_gone_wrong_is_found_and_left_out():
    nominal = ToolModel().T_E_U.matrix
    true = perturb(nominal, Calibration(translation_sd_m=0.001, rotation_sd_rad=0.003),
                   np.random.default_rng(5))
    views = _views(true, 5, 5e-5)
    bad = views[7]
    views[7] = BeadView(T_B_E=bad.T_B_E, q_u=bad.q_u + [-0.0009, 0.0023, 0.0001], bead=bad.bead)
    T_E_U, bead, _ = solve_point_target(views, nominal)
    assert outlier_views(views, T_E_U, bead) == [7]
    kept = [v for k, v in enumerate(views) if k != 7]
    T_E_U, bead, _ = solve_point_target(kept, nominal)
    assert outlier_views(kept, T_E_U, bead) == []
    assert np.linalg.norm(T_E_U[:3, 3] - true[:3, 3]) < 1e-3 and rotation_deg(T_E_U, true) < 0.3
