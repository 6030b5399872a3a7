"""The simulated patient's generic CT atlas written as a TotalSegmentator-like NIfTI folder
(its body and liver rasterised into masks on an anisotropic, rotated LPS-stored grid, its
landmarks as a 3D Slicer markups file) and read back registers like the generated atlas:
ATIR on the same simulated capture puts the liver in the same place to about a voxel.

Ground truth (the true liver) is read only to check the result.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml

import autobiopsy
from autobiopsy.context import BuildContext
from autobiopsy.hardware.sim.phantom.ct_export import R_RAS_SIM, write_ct_atlas
from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
from autobiopsy.model import Atlas, RGBDCapture
from autobiopsy.nifti_atlas import load_nifti_atlas
from autobiopsy.plugins.registration.atir import AtirConfig, AtirRegistration
from autobiopsy.plugins.registration.keypoints import ColorMarkerConfig, ColorMarkerDetector
from tests.registration.test_sim_localize import _capture

pytestmark = pytest.mark.slow  # a simulated world and its capture, ~5 s

ROOT = Path(__file__).resolve().parents[2]
SPACING_MM = (2.5, 3.0, 3.5)
VOXEL_M = 1e-3 * max(SPACING_MM)

Sim = tuple[SimWorld, RGBDCapture, Atlas, Path]  # world, capture, NIfTI atlas, its folder


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sim]:
    world = SimWorld(WorldConfig(errors="default"), seed=0)
    try:
        folder = tmp_path_factory.mktemp("lab") / "patient-ct"
        write_ct_atlas(world, folder, spacing_mm=SPACING_MM)
        yield world, _capture(world), load_nifti_atlas(folder), folder
    finally:
        world.close()


def test_nifti_atlas_is_the_generated_one_in_ras(sim: Sim
                                                 ) -> None:
    world, _, nifti, _ = sim
    gen = world.atlas()
    for name, p in gen.keypoints.items():
        np.testing.assert_allclose(nifti.keypoints[name], R_RAS_SIM @ p, atol=1e-9)
    liver_gen = gen.organs["liver"].vertices @ R_RAS_SIM.T
    centroid_gap = nifti.organs["liver"].vertices.mean(axis=0) - liver_gen.mean(axis=0)
    assert np.linalg.norm(centroid_gap) < VOXEL_M


def test_nifti_atlas_registers_like_the_generated_atlas(
        sim: Sim) -> None:
    world, cap, nifti, _ = sim
    gen = world.atlas()
    kp = ColorMarkerDetector(ColorMarkerConfig(), BuildContext(seed=0)).detect(cap)
    reg_gen = AtirRegistration(AtirConfig(), BuildContext(seed=0)).register(cap, kp, gen)
    reg_nii = AtirRegistration(AtirConfig(), BuildContext(seed=0)).register(cap, kp, nifti)

    liver_a = gen.organs["liver"].vertices
    via_gen = reg_gen.map_points(liver_a)
    via_nii = reg_nii.map_points(liver_a @ R_RAS_SIM.T)
    gap = np.linalg.norm(via_nii - via_gen, axis=1)
    print(f"liver moved {1e3 * gap.mean():.2f} mm (mean), {1e3 * gap.max():.2f} mm (max); "
          f"scale {reg_gen.scale:.4f} vs {reg_nii.scale:.4f}; fitness {reg_gen.fitness:.3f} vs "
          f"{reg_nii.fitness:.3f}")
    assert gap.mean() < VOXEL_M
    assert gap.max() < 2 * VOXEL_M
    assert reg_nii.scale == pytest.approx(reg_gen.scale, rel=0.01)
    # and the NIfTI liver's own surface lands where the generated one does
    true = world.phantom.liver_mesh_b().vertices.mean(axis=0)
    err_gen = via_gen.mean(axis=0) - true
    err_nii = reg_nii.map_points(nifti.organs["liver"].vertices).mean(axis=0) - true
    assert np.linalg.norm(err_nii - err_gen) < VOXEL_M


def test_a_profile_selects_the_nifti_atlas(tmp_path: Path, sim: Sim) -> None:
    """``workflow.atlas: <folder>`` (relative to the profile) through the engine, up to the
    registration: the same registration as the profile with the world's atlas."""
    world, _, _, folder = sim
    reports = {}
    for atlas in ("world", folder.name):
        profile = folder.parent / f"{atlas}.yaml"
        profile.write_text(yaml.safe_dump({
            "extends": str(ROOT / "profiles" / "sim-impedance.yaml"),
            "workflow": {"atlas": atlas, "stop_after": "registration", "save_frames": "none",
                         "volume_voxel_mm": 0}}))
        reports[atlas] = autobiopsy.run(profile, out_dir=tmp_path / atlas)
    for report in reports.values():
        assert report.status == "partial" and report.error is None, report.error
        assert (report.steps[-1].step, report.steps[-1].status) == ("registration", "ok")
    reg_world, reg_nii = reports["world"].registration, reports[folder.name].registration
    reg_world, reg_nii = reports["world"].registration, reports["patient-ct"].registration
    assert reg_world is not None and reg_nii is not None
    liver_a = world.atlas().organs["liver"].vertices
    gap = np.linalg.norm(reg_nii.map_points(liver_a @ R_RAS_SIM.T)
                         - reg_world.map_points(liver_a), axis=1)
    assert gap.max() < VOXEL_M
