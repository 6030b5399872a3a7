"""The liver centroid error of ATIR in ``sim-perfect`` (issue 11): the procedure up to the
registration, the registered atlas liver against the true one (in B; in-plane is x, y and depth
is z, up). With the generic atlas the depth has a floor set by the atlas's different body
shape (height factor 0.96 of a 185 mm abdomen: ~7 mm); with the atlas of the phantom's own
shape (``atlas.own_shape``) the whole error is within 1 mm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autobiopsy.engine import Engine
from autobiopsy.plugins.evaluation.ground_truth import liver_centroid_offset
from autobiopsy.profiles import load_profile

ROOT = Path(__file__).resolve().parents[2]


def _offset_mm(tmp_path: Path, *overrides: str) -> np.ndarray:
    prof = load_profile(ROOT / "profiles/sim-perfect.yaml",
                        overrides=["workflow.stop_after=registration",
                                   "workflow.save_frames=none", *overrides])
    engine = Engine(prof, out_dir=tmp_path / "run")
    report = engine.run()
    assert report.status == "partial", report.error
    world = engine.rig.world
    assert report.registration is not None and world is not None
    off = liver_centroid_offset(report.registration, world.atlas(),
                                world.organ_truth("liver"))
    return 1e3 * off


@pytest.mark.slow
def test_generic_atlas_in_plane_within_1_mm_depth_at_the_shape_floor(tmp_path: Path) -> None:
    off = _offset_mm(tmp_path)
    assert np.linalg.norm(off[:2]) <= 1.0, off
    assert 5.0 <= abs(off[2]) <= 9.0, off  # the generic atlas is 4 % thinner


@pytest.mark.slow
def test_atlas_of_the_phantoms_own_shape_within_1_mm(tmp_path: Path) -> None:
    off = _offset_mm(tmp_path, "world.params.phantom.atlas.own_shape=true")
    assert np.linalg.norm(off) <= 1.0, off


@pytest.mark.slow
def test_the_default_camera_view_holds_every_marker_on_randomised_phantom_2_seed_1(
        tmp_path: Path) -> None:
    # Issue 11: with the view at y 0.10 m (image's long side across the body) the navel marker
    # sat on the image's bottom edge; the default error model's camera pose then put it out of
    # the image in this run (KeypointsNotFound), and cut it in others.
    prof = load_profile(ROOT / "profiles/sim-impedance.yaml",
                        overrides=["workflow.stop_after=keypoints", "workflow.save_frames=none",
                                   "world.params.phantom_seed=2", "seed=1"])
    report = Engine(prof, out_dir=tmp_path / "run").run()
    assert report.status == "partial", report.error
