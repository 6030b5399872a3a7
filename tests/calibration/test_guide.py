"""The needle-guide calibration's algorithm: the needle found in B-mode frames rendered with the
true (offset) needle, its entry pixel, and the fit recovering the injected guide offset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autobiopsy.errors import CalibrationError
from autobiopsy.hardware.sim.error_model import ErrorModel, NeedleErrors
from autobiopsy.hardware.sim.needle_physics import NeedlePhysics
from autobiopsy.hardware.sim.phantom import seeded_rng
from autobiopsy.hardware.sim.ultrasound_model import BModeSimulator
from autobiopsy.plugins.calibration.guide import (
    GuideConfig,
    _direction_px,
    _pivot_px,
    bent_needle_angles,
    entry_pixel,
    find_needle_line,
    fit_guide,
    nominal_entry_px,
    seen_angle_rad,
)
from autobiopsy.tool import NeedleGuideGeometry
from tests.sensors.tissue import SlabTissue, probe_down

SKIN = 0.15
GUIDE = NeedleGuideGeometry()
PROBE = probe_down(0.50, 0.20, SKIN - 0.010)  # immersed: the face 10 mm below the surface


@pytest.fixture(scope="module")
def sim() -> BModeSimulator:
    return BModeSimulator(noise=ErrorModel().ultrasound, seed=3)  # speckle, noise, clutter


def _frame(sim: BModeSimulator, needle: NeedlePhysics, angle: float, depth: float) -> np.ndarray:
    needle.set(angle, depth)
    g = needle.geometry(PROBE, lambda p: p[:, 2] < SKIN, samples=41)
    s_entry = depth - g.depth_in_tissue_m
    ss = np.linspace(0.0, depth, 41)
    poly = np.vstack([g.pivot + s_entry * g.direction, g.curve[ss > s_entry]])
    image = sim.render(SlabTissue(SKIN), PROBE, needle=poly)
    needle.set(angle, 0.0)
    return image


def _sweep(sim: BModeSimulator, offset_sd: float, seed: int, bend: float = 0.0,
           lines: list | None = None) -> tuple[float, list[float], list[float], list[float]]:
    # default tilt and per-insertion error; by default a water-like bath: no bend
    errors = NeedleErrors(angle_offset_sd_rad=offset_sd, deflection_per_m=bend)
    needle = NeedlePhysics(GUIDE, errors, lambda s: seeded_rng(seed, s))
    angles, entries, seen = [], [], []
    for k, angle in enumerate(GuideConfig().angles_rad()):
        image = _frame(sim, needle, angle, GuideConfig().insertion_depth_m)
        line = find_needle_line(image, _pivot_px(GUIDE, (0.2, 0.2), (256.0, 0.0)),
                                _direction_px(angle, (0.2, 0.2)), seed=k)
        assert line is not None, f"no needle at {math.degrees(angle):.0f}°"
        angles.append(angle)
        entries.append(entry_pixel(line))
        seen.append(line.angle_rad())
        if lines is not None:
            lines.append(line)
    return needle.angle_offset_rad, angles, entries, seen


# seeds 5 and 13: the default offset SD and a bend mostly in the image plane (cos 0.95, 0.60
# of it); seed 1: no offset, bend cos -0.89; seed 2: no bend
@pytest.mark.parametrize(("offset_sd", "seed", "bend"),
                         [(0.0087, 5, 0.3), (0.0087, 13, 0.3), (0.0, 1, 0.3), (0.0087, 2, 0.0)])
def test_the_bend_fit_recovers_the_offset_of_a_bent_needle(sim, offset_sd, seed, bend) -> None:
    lines: list = []
    true_offset, angles, _entries, seen = _sweep(sim, offset_sd, seed, bend, lines)
    assert (abs(true_offset) > 0.002) if offset_sd else true_offset == 0.0
    # the face 10 mm below the slab's surface (PROBE), where the needle enters and bends
    bent = bent_needle_angles(lines, surface_depth_m=0.010)
    offset = float(np.mean(bent.angles_rad - np.asarray(angles)))
    assert abs(offset - true_offset) < math.radians(0.35)
    straight = float(np.mean(np.asarray(seen) - np.asarray(angles)))
    if seed == 5:  # the straight fits tilt with the bend's slope
        assert abs(straight - true_offset) > math.radians(0.6)
    if bend:  # the in-plane bend is seen, of the right sign (cos of seed 5, 13 > 0)
        assert abs(bent.curvature_per_m) > 0.1
        assert (bent.curvature_per_m < 0) == (seed in (5, 13))
    else:
        assert abs(bent.curvature_per_m) < 0.15


# seeds 5 and 1: the bend mostly in the image plane, of opposite signs (cos 0.95, -0.89)
@pytest.mark.parametrize("seed", [5, 1])
def test_without_speckle_the_bend_fit_is_unbiased(seed) -> None:
    # no speckle, noise or clutter: what is left is the method's own bias (before the bend's
    # window was re-centred to convergence: 25-35 % of the curvature missed, 0.26-0.33° off).
    # The needle's out-of-plane tilt and the elevation beam are as by default.
    noise = ErrorModel().ultrasound.model_copy(update={"speckle": False})
    clean = BModeSimulator(noise=noise, seed=3)
    lines: list = []
    true_offset, angles, _entries, _seen = _sweep(clean, 0.0087, seed, 0.3, lines)
    bent = bent_needle_angles(lines, surface_depth_m=0.010)
    offset = float(np.mean(bent.angles_rad - np.asarray(angles)))
    assert abs(offset - true_offset) < math.radians(0.25)
    physics = NeedlePhysics(GUIDE, NeedleErrors(angle_offset_sd_rad=0.0087, deflection_per_m=0.3),
                            lambda s: seeded_rng(seed, s))
    in_plane = -0.3 * math.cos(physics._bend_phase)  # the sign convention of curvature_per_m
    assert abs(bent.curvature_per_m - in_plane) < 0.25 * abs(in_plane)


def test_nominal_entry_pixel_and_its_inverse() -> None:
    a = np.deg2rad([30.0, 35.0, 40.0])
    x = nominal_entry_px(GUIDE, a)
    # pivot (-45, -10) mm: x_U = -45 + 10 tan θ mm at the face row, 5 px per mm
    assert x == pytest.approx(256.0 + (-45.0 + 10.0 * np.tan(a)) * 5.0)
    assert seen_angle_rad(GUIDE, x) == pytest.approx(a)


@pytest.mark.parametrize(("offset_sd", "seed"), [(0.0, 1), (0.0087, 2), (0.02, 5)])
def test_sweep_recovers_the_injected_offset_within_half_a_degree(sim, offset_sd, seed) -> None:
    true_offset, angles, entries, seen = _sweep(sim, offset_sd, seed)
    if offset_sd:
        assert abs(true_offset) > 0.002  # a real offset to find
    fit = fit_guide(angles, entries, GUIDE, min_views=6, line_angles_rad=seen)
    assert abs(fit.offset_rad - true_offset) < math.radians(0.5)
    assert fit.rms_after_deg <= fit.rms_before_deg + 1e-9
    # the entry pixels alone see the echo's apparent shift (the shadow behind the needle
    # darkens its deeper half): ~1.5 px at the entry row, about 1° at 1.3 px per degree
    by_pixel = fit_guide(angles, entries, GUIDE, min_views=6)
    assert 0.0 < by_pixel.offset_rad - true_offset < math.radians(2.0)
    # the fitted relation: the nominal slope (1.3 px per degree here), and the paper's form
    assert fit.slope_px_per_rad == pytest.approx(
        float(np.polyfit(angles, nominal_entry_px(GUIDE, np.asarray(angles)), 1)[0]), rel=0.3)
    assert fit.beta0_deg_per_px == pytest.approx(1.0 / math.radians(fit.slope_px_per_rad),
                                                 rel=0.1)


def test_no_needle_is_no_line(sim) -> None:
    image = sim.render(SlabTissue(SKIN), PROBE)
    angle = math.radians(35.0)
    assert find_needle_line(image, _pivot_px(GUIDE, (0.2, 0.2), (256.0, 0.0)),
                            _direction_px(angle, (0.2, 0.2))) is None


def test_too_few_views_is_a_calibration_error() -> None:
    with pytest.raises(CalibrationError, match="2 usable angle"):
        fit_guide([0.5, 0.6], [60.0, 61.0], GUIDE, min_views=6)
    with pytest.raises(CalibrationError, match="same guide angle"):
        fit_guide([0.5] * 6, [60.0] * 6, GUIDE, min_views=6)


def test_the_sweep_is_the_papers_and_a_reversed_one_is_refused() -> None:
    angles = GuideConfig().angles_rad()
    assert len(angles) == 11
    assert np.rad2deg(angles) == pytest.approx(np.arange(30.0, 40.5, 1.0))
    with pytest.raises(ValueError, match="stop_deg must not be below start_deg"):
        GuideConfig(start_deg=40.0, stop_deg=30.0)
