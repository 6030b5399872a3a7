"""The mannequin phantom: skin, markers, agar and targets, tissue labels, atlas."""

from __future__ import annotations

import numpy as np
import pytest

from autobiopsy import transforms as tf
from autobiopsy.errors import ConfigError
from autobiopsy.hardware.sim.phantom import (
    AGAR,
    AIR,
    LESION_LABEL_BASE,
    SOFT_TISSUE,
    AtlasConfig,
    Phantom,
    PhantomConfig,
)


@pytest.fixture(scope="module")
def phantom() -> Phantom:
    return Phantom(PhantomConfig(), seed=7, keypoint_placement_sd_m=0.004)


def test_skin_is_an_uneven_abdomen_at_table_height(phantom: Phantom) -> None:
    xy = np.array([[0.55, 0.0], [0.50, 0.09], [0.55, 0.20], [0.2, 0.0], [0.55, 0.6]])
    h = phantom.skin_height(xy)
    assert 0.15 < h[0] < 0.22 and 0.15 < h[1] < 0.22 and 0.15 < h[2] < 0.23
    assert h[3] == 0.0 and h[4] == 0.0  # table outside the body
    # seeded bumps make it uneven: the bumpy skin departs from the smooth body by mm
    g = np.random.default_rng(0).uniform([0.45, -0.12], [0.65, 0.18], (400, 2))
    smooth = Phantom(PhantomConfig(bump_count=0), seed=7)
    dev = phantom.skin_height(g) - smooth.skin_height(g)
    assert 0.001 < np.abs(dev).max() < 0.012
    n = phantom.skin_normal(g)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0) and np.all(n[:, 2] > 0.5)


@pytest.mark.parametrize("yaw", [0.0, 0.5])
def test_normals_match_the_height_gradient(yaw: float) -> None:
    phantom = Phantom(PhantomConfig(yaw_rad=yaw), seed=7)
    g = np.random.default_rng(1).uniform([-0.1, -0.12], [0.1, 0.18], (50, 2))
    g = g @ tf.rotz(yaw)[:2, :2].T + phantom.config.center_xy_m
    e = 1e-5
    hx = (phantom.skin_height(g + [e, 0]) - phantom.skin_height(g - [e, 0])) / (2 * e)
    hy = (phantom.skin_height(g + [0, e]) - phantom.skin_height(g - [0, e])) / (2 * e)
    fd = np.column_stack([-hx, -hy, np.ones(len(g))])
    fd /= np.linalg.norm(fd, axis=1, keepdims=True)
    assert np.abs(fd - phantom.skin_normal(g)).max() < 0.02
    # large queries take the other interpolation path and agree
    many = np.vstack([g, np.random.default_rng(2).uniform([0.3, -0.4], [0.8, 0.4], (3000, 2))])
    h_many = phantom.skin_height(many)
    assert np.allclose(h_many[:50], phantom.skin_height(g), atol=1e-12)
    assert np.allclose(phantom.tissue(np.column_stack([many, h_many - 0.01])).label[:50] > 0,
                       True)


def test_markers_sit_on_the_skin_near_their_landmarks(phantom: Phantom) -> None:
    assert set(phantom.markers) == {"left_chest", "right_chest", "navel"}
    for name, m in phantom.markers.items():
        skin = phantom.skin_height(m[None, :2])[0]
        assert -1e-9 <= m[2] - skin < 0.004  # the disc rests on the skin (bridging the navel)
        off = np.linalg.norm(m[:2] - phantom.landmarks[name][:2])
        assert 0 < off < 0.02
        assert len(phantom.marker_colors[name]) == 3
    # patient's left is +x (away from the robot), head towards +y
    assert phantom.markers["left_chest"][0] > phantom.markers["right_chest"][0]
    assert phantom.markers["navel"][1] < phantom.markers["left_chest"][1]
    exact = Phantom(PhantomConfig(), seed=7, keypoint_placement_sd_m=0.0)
    for name in exact.markers:
        assert np.allclose(exact.markers[name][:2], exact.landmarks[name][:2])
        assert exact.markers[name][2] - exact.landmarks[name][2] == pytest.approx(0, abs=0.004)


def test_lesions_inside_agar_at_depth(phantom: Phantom) -> None:
    cfg = phantom.config
    assert len(phantom.lesions) == 3
    centers = np.array([les.center for les in phantom.lesions])
    labels = phantom.tissue(centers).label
    assert list(labels) == [LESION_LABEL_BASE + k for k in range(3)]
    for les in phantom.lesions:
        assert 0.0075 <= les.radius_m <= 0.010
        depth = phantom.skin_height(les.center[None, :2])[0] - les.center[2]
        assert 0.03 <= depth <= 0.08
        # the whole sphere is in agar: points just outside it are agar
        ring = les.center + (les.radius_m + 0.002) * np.array(
            [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
        assert np.all(phantom.tissue(ring).label == AGAR)
    for i in range(3):
        for j in range(i):
            gap = (np.linalg.norm(centers[i] - centers[j]) - phantom.lesions[i].radius_m
                   - phantom.lesions[j].radius_m)
            assert gap >= cfg.min_lesion_gap_m - 1e-9


def test_tissue_labels_and_echogenicity(phantom: Phantom) -> None:
    les = phantom.lesions[0]
    pts = np.array([les.center, les.center + [0, 0, les.radius_m + 0.003],
                    [0.55, -0.10, 0.10], [0.55, -0.10, 0.30], [0.55, -0.10, -0.01]])
    ts = phantom.tissue(pts)
    assert list(ts.label) == [LESION_LABEL_BASE, AGAR, SOFT_TISSUE, AIR, AIR]
    assert ts.label.dtype == np.int16 and ts.echogenicity.dtype == np.float32
    assert ts.echogenicity[0] > ts.echogenicity[2] > ts.echogenicity[1] > 0  # foam, tissue, agar
    assert ts.echogenicity[3] == 0
    assert ts.attenuation_db_cm_mhz[0] > ts.attenuation_db_cm_mhz[2] > \
        ts.attenuation_db_cm_mhz[1]
    hypo = Phantom(PhantomConfig(lesion_echogenicity=0.2), seed=7)
    assert hypo.tissue(pts[:1]).echogenicity[0] < hypo.tissue(pts[1:2]).echogenicity[0]


def test_configurable_lesions() -> None:
    cfg = PhantomConfig(lesion_offsets_m=[(0.0, 0.0, 0.05), (0.03, -0.03, 0.04)],
                        lesion_diameters_m=[0.012, 0.018])
    ph = Phantom(cfg, seed=1)
    assert [round(les.radius_m, 4) for les in ph.lesions] == [0.006, 0.009]
    top = ph.skin_height(ph.lesions[0].center[None, :2])[0]
    assert top - ph.lesions[0].center[2] == pytest.approx(0.05)
    assert len(Phantom(PhantomConfig(lesion_count=5, lesion_diameter_range_m=(0.01, 0.012)),
                       seed=2).lesions) == 5
    with pytest.raises(ConfigError):
        Phantom(PhantomConfig(lesion_offsets_m=[(0.2, 0.0, 0.05)]), seed=1)


def test_same_seed_same_phantom_other_seed_differs() -> None:
    a, b, c = Phantom(seed=3), Phantom(seed=3), Phantom(seed=4)
    assert [les.center.tolist() for les in a.lesions] == [les.center.tolist() for les in b.lesions]
    assert np.array_equal(a.surface_mesh()[0], b.surface_mesh()[0])
    assert not np.allclose([les.center for les in a.lesions], [les.center for les in c.lesions])


def test_surface_mesh_lies_on_the_skin(phantom: Phantom) -> None:
    v, t = phantom.surface_mesh()
    assert t.dtype == np.int32 and t.max() < len(v)
    on_top = (v[:, 2] > 0.05) & (phantom.skin_normal(v[:, :2])[:, 2] > 0.7)
    assert on_top.sum() > 1000
    assert np.abs(v[on_top, 2] - phantom.skin_height(v[on_top, :2])).max() < 5e-4


def test_atlas_differs_by_the_configured_similarity() -> None:
    cfg = PhantomConfig(atlas=AtlasConfig(height_factor=1.0, width_factor=1.0, scale=1.08,
                                          translation_m=(0.05, 0.0, -0.02),
                                          rotation_rpy_rad=(0.0, 0.05, 0.1)))
    ph = Phantom(cfg, seed=5)
    atlas = ph.atlas()
    assert set(atlas.keypoints) == {"left_chest", "right_chest", "navel"}
    assert "liver" in atlas.organs and atlas.skin.frame == "A"
    T = ph.T_B_A_true
    s = np.cbrt(np.linalg.det(T[:3, :3]))
    assert s == pytest.approx(1 / 1.08)
    # keypoints map onto the smooth body's landmarks
    smooth = Phantom(cfg.model_copy(update={"bump_count": 0, "navel_depth_m": cfg.navel_depth_m}),
                     seed=5)
    for name, k in atlas.keypoints.items():
        assert np.allclose(tf.apply(T, k), smooth.landmarks[name], atol=1e-3)
    # the atlas liver maps onto the true liver
    assert np.allclose(tf.apply(T, atlas.organs["liver"].vertices),
                       ph.liver_mesh_b().vertices, atol=1e-9)
    # and it is really somewhere else: a few cm and degrees away
    raw_dist = np.linalg.norm(atlas.keypoints["navel"] - ph.landmarks["navel"])
    assert raw_dist > 0.05


def test_default_atlas_has_shape_differences(phantom: Phantom) -> None:
    atlas = phantom.atlas()
    skin_b = tf.apply(phantom.T_B_A_true, atlas.skin.vertices)
    top = skin_b[:, 2] > 0.12
    dz = skin_b[top, 2] - phantom.skin_height(skin_b[top, :2])
    # a thinner, wider generic body without the mannequin's bumps
    assert 0.002 < np.abs(dz).mean() < 0.03
    liver = phantom.liver_mesh_b().vertices
    c = liver.mean(axis=0)
    assert phantom.tissue(c[None]).label[0] in (SOFT_TISSUE, AGAR)
    # the agar block (and so the targets) lies under the liver's skin projection
    lo, hi = liver[:, :2].min(axis=0), liver[:, :2].max(axis=0)
    for les in phantom.lesions:
        assert np.all(les.center[:2] > lo) and np.all(les.center[:2] < hi)
