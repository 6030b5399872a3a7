"""The ``hough`` and ``cht-cir`` detectors on synthesised B-mode-like images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import autobiopsy
from autobiopsy.errors import DetectionFailed
from autobiopsy.model import UltrasoundFrame
from autobiopsy.plugins.detection.cht_cir import (
    ChtCirConfig,
    axial_sectors,
    passes_cir,
    sector_passes,
)
from autobiopsy.plugins.detection.circle_pipeline import HoughConfig, make_candidate, prepare
from autobiopsy.plugins.detection.rings import radial_profile
from tests.detection.synth import disc_mask, frame, ring_mask, speckle_db, to_image

LESION = (170.0, 250.0, 40.0)
RING = (360.0, 250.0)


def near(dets, x, y, tol):
    return [d for d in dets if np.hypot(d.center_px[0] - x, d.center_px[1] - y) <= tol]


def lesion_and_echo_ring(seed: int) -> np.ndarray:
    db = speckle_db(seed)
    db[disc_mask(*LESION)] += 10.0  # hyperechoic lesion, +10 dB
    db[ring_mask(*RING, 32, 42)] += 12.0  # bright echo ring, ordinary interior
    return to_image(db)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cir_keeps_the_lesion_and_rejects_the_echo_ring(seed):
    img = lesion_and_echo_ring(seed)
    hough = autobiopsy.create("detector", "hough").detect(frame(img))
    cir = autobiopsy.create("detector", "cht-cir").detect(frame(img))
    # The Hough step alone circles both structures (and speckle besides) ...
    assert near(hough, *LESION[:2], 15) and near(hough, *RING, 25)
    assert len(hough) > len(cir)
    # ... the rejection test keeps exactly the lesion.
    found = near(cir, *LESION[:2], 8)
    assert len(found) == 1 and len(cir) == 1
    assert abs(found[0].radius_px - LESION[2]) < 8
    assert 0.0 < found[0].score <= 1.0


@pytest.mark.parametrize("seed", [20, 21, 22])
def test_speckle_alone_gives_hough_circles_but_no_cir_detection(seed):
    img = to_image(speckle_db(seed))
    # the same, sensitive Hough step for both (no edge budget: every chance circle counts)
    sensitive = {"param1": 12.0, "param2": 8.0, "max_edge_fraction": 1.0}
    assert len(autobiopsy.create("detector", "hough", **sensitive).detect(frame(img))) >= 3
    assert autobiopsy.create("detector", "cht-cir", **sensitive).detect(frame(img)) == []


@pytest.mark.parametrize("seed", [10, 11])
def test_hypoechoic_mode_finds_a_dark_lesion(seed):
    db = speckle_db(seed)
    db[disc_mask(256, 250, 35)] -= 10.0
    img = to_image(db)
    dark = autobiopsy.create("detector", "cht-cir", polarity="hypoechoic").detect(frame(img))
    bright = autobiopsy.create("detector", "cht-cir").detect(frame(img))
    assert len(near(dark, 256, 250, 8)) == 1
    assert not near(bright, 256, 250, 35)
    # its target pixels are the dark ones
    px = near(dark, 256, 250, 8)[0].pixels
    assert len(px) > 0.5 * np.pi * 35**2
    assert np.mean(img[px[:, 1], px[:, 0]]) < np.mean(img) - 20


def test_target_pixels_inside_the_circle_above_i0():
    img = np.full((512, 512), 100, np.uint8)
    img[disc_mask(300, 200, 40)] = 200
    f = UltrasoundFrame(image=img, index=7)
    (det,) = autobiopsy.create("detector", "cht-cir").detect(f)
    assert det.frame_index == 7
    assert np.hypot(det.center_px[0] - 300, det.center_px[1] - 200) < 1.5
    assert abs(det.radius_px - 40) < 3
    px = det.pixels
    assert px.dtype == np.int32 and px.shape[1] == 2
    assert np.all(np.hypot(px[:, 0] - det.center_px[0], px[:, 1] - det.center_px[1])
                  <= det.radius_px + 1e-9)
    # The default adaptive I0 lies below the surround level: the whole disc is target ...
    assert np.mean(img[px[:, 1], px[:, 0]] == 200) > 0.95
    assert len(px) == pytest.approx(np.pi * 40**2, rel=0.1)
    # ... the paper's midpoint I0 keeps only the bright pixels (to the working resolution).
    (mid,) = autobiopsy.create("detector", "cht-cir", i0_fraction=0.5).detect(f)
    dark = img[mid.pixels[:, 1], mid.pixels[:, 0]] != 200
    assert dark.mean() < 0.02
    assert np.all(np.abs(np.hypot(*(mid.pixels[dark] - [300, 200]).T) - 40) <= 2.5)
    assert len(mid.pixels) == pytest.approx(np.pi * 40**2, rel=0.1)
    # An explicit I0 (grey levels) above the lesion keeps no pixel; a stride thins the grid.
    high = autobiopsy.create("detector", "cht-cir", i0=220).detect(f)
    assert len(high) == 1 and len(high[0].pixels) == 0
    (thin,) = autobiopsy.create("detector", "cht-cir", pixel_stride=2).detect(f)
    assert len(thin.pixels) == pytest.approx(len(px) / 4, rel=0.1)
    assert np.all(thin.pixels % 2 == 0)


def test_whole_ring_test_alone_accepts_a_boundary_the_sector_test_rejects():
    """A circle on a straight bright/dark boundary: brighter inside than around on average,
    but the drop only exists on the dark side."""
    img = np.full((256, 256), 120, np.uint8)
    img[:, 140:] = 40  # dark half-plane to the right of x = 140
    cfg = ChtCirConfig(downsample=1, blur_sigma_px=0.0, refine=False)
    prep = prepare(img, cfg)
    delta = prep.lengths.delta_px
    cand = make_candidate(prep, 125.0, 128.0, 20.0, delta, cfg.sectors)
    whole_only = cfg.model_copy(update={"min_sector_fraction": 0.0})
    assert passes_cir(prep, cand, delta, whole_only)
    assert not passes_cir(prep, cand, delta, cfg)
    passed = sector_passes(prep, cand, delta, cfg.sector_contrast_db, cfg.min_valid_fraction)
    assert 0 < passed.sum() < cfg.sectors  # only the sectors facing the dark side


def test_bright_band_between_shadows_fails_the_axial_sectors():
    img = np.full((256, 256), 120, np.uint8)
    img[130:, :100] = 40
    img[130:, 156:] = 40  # two shadows; a bright band between them below y = 130
    img[200:, :] = 40
    cfg = ChtCirConfig(downsample=1, blur_sigma_px=0.0, refine=False,
                       min_sector_fraction=0.5)
    prep = prepare(img, cfg)
    delta = prep.lengths.delta_px
    cand = make_candidate(prep, 128.0, 175.0, 24.0, delta, cfg.sectors)
    passed = sector_passes(prep, cand, delta, cfg.sector_contrast_db, 0.5)
    axial = axial_sectors(cfg.sectors)
    mids = -np.pi + (axial + 0.5) * (2 * np.pi / cfg.sectors)
    assert not passed[axial[mids < 0]].any()  # no drop towards the probe
    assert passed[axial[mids > 0]].all()  # the dark layer below does drop
    assert not passes_cir(prep, cand, delta, cfg)
    assert passes_cir(prep, cand, delta,
                      cfg.model_copy(update={"require_axial": False}))


def test_radial_profile_disc_and_ring_means():
    img = np.zeros((101, 101), np.float32)
    yy, xx = np.mgrid[0:101, 0:101]
    img[np.hypot(xx - 50, yy - 50) < 10] = 10.0
    p = radial_profile(img, np.ones(img.shape, bool), (50.0, 50.0), 30.0, n_sectors=4)
    assert p.disc_mean(10.0) == pytest.approx(10.0)
    assert p.annulus_mean(12.0, 30.0) == pytest.approx(0.0)
    assert p.disc_mean(20.0) == pytest.approx(10.0 * (np.pi * 100) / (np.pi * 400), rel=0.05)
    assert np.allclose(p.sector_means(0.0, 10.0), 10.0)
    half = np.ones(img.shape, bool)
    half[:, 51:] = False
    q = radial_profile(img, half, (50.0, 50.0), 30.0)
    assert q.valid_fraction(12.0, 30.0) == pytest.approx(0.5, abs=0.05)
    edge = radial_profile(img, np.ones(img.shape, bool), (0.0, 0.0), 20.0)
    assert edge.valid_fraction(0.0, 20.0) == pytest.approx(0.25, abs=0.05)


@pytest.mark.parametrize("name", ["hough", "cht-cir"])
def test_bad_input_raises_detection_failed(name):
    det = autobiopsy.create("detector", name)
    with pytest.raises(DetectionFailed):
        det.detect(UltrasoundFrame.model_construct(image=np.zeros((64, 64), np.float32)))
    with pytest.raises(DetectionFailed):
        det.detect(UltrasoundFrame.model_construct(image=np.zeros((64, 64, 3), np.uint8)))
    with pytest.raises(DetectionFailed):
        det.detect(UltrasoundFrame(image=np.zeros((8, 8), np.uint8)))
    with pytest.raises(DetectionFailed):
        det.detect(np.zeros((64, 64), np.uint8))  # type: ignore[arg-type]


def test_blank_frame_and_sector_border_give_nothing():
    det = autobiopsy.create("detector", "cht-cir")
    assert det.detect(UltrasoundFrame(image=np.zeros((512, 512), np.uint8))) == []
    # a bright imaged sector on black: its border is not a lesion
    img = np.zeros((512, 512), np.uint8)
    img[disc_mask(256, -200, 650) & ~disc_mask(256, -200, 220)] = 150
    assert det.detect(UltrasoundFrame(image=img)) == []


def test_configs_validate_units_and_ranges():
    with pytest.raises(ValueError):
        HoughConfig(min_radius_px=30, max_radius_px=20)
    with pytest.raises(ValueError):
        HoughConfig(method="gradient_alt", param2=12)
    with pytest.raises(ValueError):
        ChtCirConfig(unknown_key=1)
    assert ChtCirConfig(polarity="hypoechoic").polarity == "hypoechoic"


@pytest.mark.parametrize("polarity", ["hyperechoic", "hypoechoic"])
def test_sector_passes_is_the_per_sector_cir_test(polarity):
    """The one-pass sector test equals Eq. 4 per sector from the profile's own sector means
    and valid fractions, on candidates around a lesion, its ring and the image border."""
    img = lesion_and_echo_ring(4)
    img[:, :30] = 0  # a border outside the imaged sector
    cfg = ChtCirConfig(polarity=polarity)
    prep = prepare(img, cfg)
    delta = prep.lengths.delta_px / prep.scale
    tested = 0
    for x, y, r in [(85.0, 125.0, 20.0), (180.0, 125.0, 18.0), (12.0, 120.0, 15.0),
                    (85.5, 124.0, 14.5), (130.0, 40.0, 25.0)]:
        cand = make_candidate(prep, x, y, r, delta, cfg.sectors)
        p = cand.profile
        w0, w1 = prep.db(p.sector_means(0.0, r)), prep.db(p.sector_means(0.0, r + delta))
        a1 = prep.db(p.sector_means(r, r + delta))
        a2 = prep.db(p.sector_means(r + delta, r + 2.0 * delta))
        vf = p.sector_valid_fractions(r, r + 2.0 * delta)
        for margin in (0.0, 1.5, 4.0):
            for least in (0.5, 0.9):
                with np.errstate(invalid="ignore"):
                    want = (vf >= least) & (w0 - a1 >= margin) & (w1 - a2 >= margin)
                got = sector_passes(prep, cand, delta, margin, least)
                assert np.array_equal(got, want)
                tested += int(got.any()) + int(not got.all())
    assert tested > 10  # both outcomes occur


def test_invalid_pixels_are_filled_with_the_valid_mean():
    """Outside the imaged sector the working image holds the rounded mean of the valid
    pixels (so the sector border is no edge), inside it the downsampled image."""
    img = lesion_and_echo_ring(5)
    yy, xx = np.mgrid[0:512, 0:512]
    img[np.hypot(xx - 256, yy + 100) > 560] = 0  # a convex sector's curved bottom
    img[:, :40] = 0
    prep = prepare(img, ChtCirConfig())
    small = cv2.resize(img, (256, 256), interpolation=cv2.INTER_AREA)
    assert prep.filled is not None
    assert 0.2 < (~prep.valid).mean() < 0.5
    mean = small[prep.valid].astype(np.float64).sum() / prep.valid.sum()
    assert np.all(prep.filled[~prep.valid] == round(mean))
    assert np.array_equal(prep.filled[prep.valid], small[prep.valid])


def test_valid_region_is_reused_while_the_sector_stays_and_redone_when_it_changes():
    """The imaged sector is flood-filled once per geometry: a new frame with the same zero
    pixels gets the same (read-only) region, a changed sector — or another image shape —
    its own, equal to a fresh computation."""
    from autobiopsy.plugins.detection import circle_pipeline

    def fresh(img: np.ndarray) -> np.ndarray:
        circle_pipeline._SECTORS.clear()
        return circle_pipeline.valid_region(img).copy()

    rng = np.random.default_rng(6)
    yy, xx = np.mgrid[0:256, 0:256]
    sector = np.hypot(xx - 128, yy + 60) < 300
    sector &= np.abs(np.arctan2(xx - 128, yy + 60)) < 0.6
    a = np.where(sector, rng.integers(1, 256, (256, 256)), 0).astype(np.uint8)
    b = np.where(sector, rng.integers(1, 256, (256, 256)), 0).astype(np.uint8)
    a[100:110, 100:110] = 0  # a dark hole inside the sector stays valid
    b[100:110, 100:110] = 0
    want = fresh(a)
    assert want[105, 105] and not want[0, 0] and want.sum() < sector.sum() + 1
    first = circle_pipeline.valid_region(a)
    assert circle_pipeline.valid_region(b) is first  # same geometry: reused
    assert not first.flags.writeable
    narrower = np.where(np.abs(xx - 128) < 50, b, 0).astype(np.uint8)
    got = circle_pipeline.valid_region(narrower)
    assert got is not first and np.array_equal(got, fresh(narrower))
    assert got.sum() < first.sum()
    small = a[:128, :200].copy()
    assert np.array_equal(circle_pipeline.valid_region(small), fresh(small))
    assert circle_pipeline.valid_region(np.full((64, 64), 7, np.uint8)).all()
