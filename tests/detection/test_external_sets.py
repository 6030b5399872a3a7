"""``cht-cir`` on ultrasound the project did not make: the shipped PyMUST set
(``datasets/us_pymust``, made by ``scripts/make_us_dataset.py``), and the parts of the detector
that let it generalise (lengths in mm through ``spacing_mm``, denoising from the measured
speckle, bounded work per frame)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import autobiopsy
from autobiopsy.model import UltrasoundFrame
from autobiopsy.plugins.detection import cht_cir, circle_pipeline
from autobiopsy.plugins.detection.circle_pipeline import (
    HoughConfig,
    pixel_scale,
    vote_threshold,
)
from autobiopsy.plugins.detection.scale import speckle_size_px

ROOT = Path(__file__).resolve().parents[2]
SET = ROOT / "datasets" / "us_pymust"
TRUTH = json.loads((SET / "truth.json").read_text())
SPACING = tuple(TRUTH["settings"]["spacing_mm"])


def frames() -> list[tuple[UltrasoundFrame, list[dict]]]:
    out = []
    for rec in TRUTH["frames"]:
        img = cv2.imread(str(SET / rec["image"]), cv2.IMREAD_GRAYSCALE)
        out.append((UltrasoundFrame(image=img, spacing_mm=SPACING, index=rec["index"]),
                    rec["lesions"]))
    return out


FRAMES = frames()


def match(dets, lesions, tol_px):
    """(true positives, false positives) of ``dets`` against ``lesions``, greedy."""
    used: set[int] = set()
    fp = 0
    for d in dets:
        best = [j for j, les in enumerate(lesions) if j not in used
                and np.hypot(*(d.center_px - les["center_px"])) <= 0.5 * les["radius_px"]
                + tol_px]
        if best:
            used.add(best[0])
        else:
            fp += 1
    return len(used), fp


def test_the_shipped_set_is_whole_and_small():
    assert len(FRAMES) >= 8
    # every shipped frame is indexed, with its own ground-truth file
    assert sorted(p.name for p in SET.glob("frame_*.png")) == sorted(
        rec["image"] for rec in TRUTH["frames"])
    assert all((SET / rec["image"]).with_suffix(".json").exists() for rec in TRUTH["frames"])
    total = sum(p.stat().st_size for p in SET.iterdir())
    assert total <= 20e6
    kinds = {(les["diameter_mm"], les["polarity"]) for _, ls in FRAMES for les in ls}
    assert {(10.0, "hyperechoic"), (20.0, "hyperechoic"), (10.0, "hypoechoic")} <= kinds
    assert any(not ls for _, ls in FRAMES)  # frames without lesions
    for f, lesions in FRAMES:
        img = f.image
        assert img.shape == tuple(TRUTH["settings"]["shape"]) and img.dtype == np.uint8
        assert img[0, 0] == 0 and img[0, -1] == 0  # outside the convex sector
        for les in lesions:
            x, y = (round(v) for v in les["center_px"])
            assert img[y, x] > 0  # every inclusion lies in the imaged sector
            assert les["polarity"] == ("hyperechoic" if les["contrast_db"] > 0
                                       else "hypoechoic")


def test_cht_cir_finds_the_bright_lesions_of_10_mm_and_more():
    """Nine in ten of them, +10 dB and +6 dB alike, with at most one false positive in
    twenty detections (``docs/results.md``: the two misses lie 32–34 mm off axis, where the
    single diverging wave images worst)."""
    det = autobiopsy.create("detector", "cht-cir")
    tp = fp = n = tp10 = n10 = 0
    for f, lesions in FRAMES:
        bright = [les for les in lesions if les["polarity"] == "hyperechoic"]
        big = [les for les in bright if les["diameter_mm"] >= 10.0]
        dets = det.detect(f)
        # detections on small bright lesions count neither way
        small = [les for les in bright if les["diameter_mm"] < 10.0]
        dets = [d for d in dets if match([d], small, 5.0)[0] == 0]
        t, p = match(dets, big, 5.0)
        tp, fp, n = tp + t, fp + p, n + len(big)
        strong = [les for les in big if les["contrast_db"] >= 10.0]
        tp10, n10 = tp10 + match(dets, strong, 5.0)[0], n10 + len(strong)
    assert n >= 6 and n10 >= 3
    assert tp10 / n10 >= 0.9
    # the floor at what the detector reaches on the shipped set (19 of 21, 1 false positive)
    assert tp / n >= 0.9
    assert tp / max(tp + fp, 1) >= 0.95


def test_hypoechoic_mode_finds_dark_lesions_the_default_mode_ignores():
    dark = autobiopsy.create("detector", "cht-cir", polarity="hypoechoic")
    bright = autobiopsy.create("detector", "cht-cir")
    found = missed_by_bright = n = 0
    for f, lesions in FRAMES:
        targets = [les for les in lesions if les["polarity"] == "hypoechoic"
                   and les["diameter_mm"] >= 15.0 and les["contrast_db"] <= -10.0]
        if not targets:
            continue
        n += len(targets)
        found += match(dark.detect(f), targets, 5.0)[0]
        missed_by_bright += len(targets) - match(bright.detect(f), targets, 5.0)[0]
    assert n >= 1
    assert found >= 0.5 * n
    assert missed_by_bright == n


def test_lengths_follow_the_frame_spacing():
    """The same frame at half the resolution (0.4 mm pixels) gives the same lesions in mm."""
    det = autobiopsy.create("detector", "cht-cir")
    f = next(f for f, ls in FRAMES
             if any(les["diameter_mm"] >= 15 and les["contrast_db"] >= 10 for les in ls))
    small = cv2.resize(f.image, (256, 256), interpolation=cv2.INTER_AREA)
    coarse = UltrasoundFrame(image=small, spacing_mm=(0.4, 0.4))
    fine_mm = {(round(x * 0.2), round(y * 0.2)) for x, y in (d.center_px for d in det.detect(f))}
    coarse_dets = det.detect(coarse)
    assert coarse_dets
    for d in coarse_dets:
        x, y = d.center_px * 0.4
        assert any(np.hypot(x - a, y - b) <= 2.0 for a, b in fine_mm)
    cfg = HoughConfig()
    a = pixel_scale(cfg, f.image, None, (0.2, 0.2))
    b = pixel_scale(cfg, small, None, (0.4, 0.4))
    assert (a.min_radius_px, a.max_radius_px, a.delta_px) == pytest.approx(
        (2 * b.min_radius_px, 2 * b.max_radius_px, 2 * b.delta_px))
    assert (a.downsample, b.downsample) == (2, 1)  # the same 0.4 mm working grid


@pytest.mark.parametrize("sigma", [1.0, 1.5, 2.0])
def test_speckle_size_is_the_autocorrelation_width(sigma):
    """Within 20 % for speckle of 3–7 px FWHM (the local-mean removal over 32 px narrows
    wider speckle: −30 % at 17 px)."""
    rng = np.random.default_rng(3)
    field = cv2.GaussianBlur(rng.normal(0.0, 1.0, (512, 512)), (0, 0), sigma)
    img = np.clip(128 + field / field.std() * 30, 1, 255).astype(np.uint8)
    size = speckle_size_px(img, np.ones(img.shape, bool))
    assert size is not None
    # A Gaussian-blurred white noise has a Gaussian autocorrelation of σ·√2: FWHM 3.33 σ.
    assert size == pytest.approx((3.33 * sigma, 3.33 * sigma), rel=0.2)


def test_speckle_size_none_without_texture_and_blur_from_it():
    flat = np.full((512, 512), 120, np.uint8)
    assert speckle_size_px(flat, np.ones(flat.shape, bool)) is None
    cfg = HoughConfig()
    assert pixel_scale(cfg, flat, None).blur_sigma_px == pytest.approx(2.0 / 0.2)
    coarse = pixel_scale(cfg, FRAMES[0][0].image, None)
    assert 3.0 < coarse.speckle_px < 6.0  # PyMUST's speckle at 0.2 mm
    lo, hi = cfg.blur_sigma_range_mm
    assert coarse.blur_sigma_px == pytest.approx(
        np.clip(cfg.blur_speckles * coarse.speckle_px, lo / 0.2, hi / 0.2))


def test_vote_threshold_grows_with_the_edge_density_only_past_the_budget():
    rng = np.random.default_rng(0)
    busy = np.where(rng.random((256, 256)) > 0.5, 200, 40).astype(np.uint8)
    quiet = np.full((256, 256), 100, np.uint8)
    quiet[100:140, 100:140] = 180
    assert vote_threshold(quiet, 25.0, 10.0, 0.03) == 10.0
    assert vote_threshold(busy, 25.0, 10.0, 0.03) > 20.0
    assert vote_threshold(busy, 25.0, 10.0, 1.0) == 10.0


def test_work_per_frame_is_bounded(monkeypatch):
    """A frame full of bright discs: at most ``max_refined`` candidates get refined."""
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:512, 0:512]
    img = rng.normal(100.0, 15.0, (512, 512))
    for _ in range(60):
        cx, cy, r = rng.uniform(0, 512), rng.uniform(0, 512), rng.uniform(12, 50)
        img[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] += 60.0
    frame = UltrasoundFrame(image=np.clip(img, 1, 255).astype(np.uint8))
    calls = []
    real = cht_cir.ChtCirDetector._refined

    def counted(self, prep, c, delta):
        calls.append(c)
        return real(self, prep, c, delta)

    monkeypatch.setattr(cht_cir.ChtCirDetector, "_refined", counted)
    autobiopsy.create("detector", "cht-cir", max_refined=2).detect(frame)
    assert 1 <= len(calls) <= 2
    calls.clear()
    autobiopsy.create("detector", "cht-cir", max_refined=12, max_edge_fraction=1.0).detect(frame)
    assert len(calls) > 2


def _worst_case_images() -> list[np.ndarray]:
    """Frames that maximise the detector's work: dense bright discs on noise, blob texture,
    white noise, concentric rings, a checkerboard (as in ``benchmarks/detection.py``)."""
    rng = np.random.default_rng(2)
    yy, xx = np.mgrid[0:512, 0:512]
    discs = rng.normal(100.0, 20.0, (512, 512))
    for _ in range(60):
        cx, cy, r = rng.uniform(0, 512), rng.uniform(0, 512), rng.uniform(10, 60)
        discs[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] += 60.0
    blobs = 128.0 + 120.0 * np.sign(cv2.GaussianBlur(rng.normal(0.0, 1.0, (512, 512)),
                                                     (0, 0), 12.0))
    noise = rng.uniform(1.0, 255.0, (512, 512))
    rings = 128.0 + 100.0 * np.sin(np.hypot(xx - 256, yy - 200) / 6.0)
    checker = np.where(((xx // 40) + (yy // 40)) % 2 == 0, 60.0, 200.0)
    return [np.clip(a, 1, 255).astype(np.uint8) for a in (discs, blobs, noise, rings, checker)]


def test_profiles_and_refits_per_frame_are_capped_on_worst_case_frames(monkeypatch):
    """The work per frame is counted, not timed: on frames full of edges and circle-like
    structures, the Hough step yields at most ``max_candidates`` circles, each gets one
    best-radius profile, and at most ``max_refined`` of them are refitted, each with at most
    four more profiles (its sector profile, the retest's best radius and two alternatives)
    and a final local refit (one profile)."""
    counts = {"profiles": 0, "refits": 0, "circles": 0}
    real_profile, real_refit = cht_cir.radial_profile, cht_cir.refine_circle
    real_hough = cht_cir.hough_circles
    real_make = circle_pipeline.radial_profile

    def profile(*a, **k):
        counts["profiles"] += 1
        return real_profile(*a, **k)

    def make(*a, **k):
        counts["profiles"] += 1
        return real_make(*a, **k)

    def refit(*a, **k):
        counts["refits"] += 1
        return real_refit(*a, **k)

    def hough(*a, **k):
        out = real_hough(*a, **k)
        counts["circles"] = max(counts["circles"], len(out))
        return out

    monkeypatch.setattr(cht_cir, "radial_profile", profile)
    monkeypatch.setattr(circle_pipeline, "radial_profile", make)
    monkeypatch.setattr(cht_cir, "refine_circle", refit)
    monkeypatch.setattr(cht_cir, "hough_circles", hough)
    det = autobiopsy.create("detector", "cht-cir")
    cfg = det.config
    busiest = 0
    for img in _worst_case_images():
        counts.update(profiles=0, refits=0)
        det.detect(UltrasoundFrame(image=img))
        assert counts["profiles"] <= cfg.max_candidates + 5 * cfg.max_refined
        assert counts["refits"] <= 2 * cfg.max_refined
        busiest = max(busiest, counts["profiles"])
    assert counts["circles"] <= cfg.max_candidates
    assert busiest > cfg.max_candidates  # the frames do fill the candidate and refit slots
    # and the caps are what holds the count: lifted, the same frames cost more
    counts.update(profiles=0, refits=0)
    autobiopsy.create("detector", "cht-cir", max_candidates=40, max_refined=20,
                      max_edge_fraction=1.0).detect(UltrasoundFrame(image=_worst_case_images()[0]))
    assert counts["profiles"] > cfg.max_candidates + 5 * cfg.max_refined


def test_row_autocorrelation_is_the_sum_of_the_rows_autocorrelations():
    """The lag sums behind the speckle widths: each row's own autocorrelation (no product
    across a row end), summed over the rows, at every lag up to the one asked for."""
    from autobiopsy.plugins.detection.scale import _max_lag, _row_autocorrelation

    z = np.random.default_rng(5).normal(size=(64, 64))
    lags = _max_lag(64)
    full = sum(np.correlate(row, row, "full")[63:63 + lags + 1] for row in z)
    assert _row_autocorrelation(z, lags) == pytest.approx(full, rel=1e-12, abs=1e-9)
    assert _row_autocorrelation(z.T, lags)[1] == pytest.approx(float((z[1:] * z[:-1]).sum()))


@pytest.mark.parametrize(("sigma_y", "axial"), [(5.0, 14.2), (6.0, None)])
def test_speckle_wider_than_a_quarter_patch_is_structure(sigma_y, axial):
    """The lags stop at the widest accepted width (16 px on 64): axially stretched texture
    just below it is measured (14.2 px), just above it (about 17 px) it is rejected as
    structure, its half maximum lying beyond the last lag."""
    rng = np.random.default_rng(4)
    field = cv2.GaussianBlur(rng.normal(0.0, 1.0, (512, 512)), (0, 0), sigmaX=0.8,
                             sigmaY=sigma_y)
    img = np.clip(128 + field / field.std() * 30, 1, 255).astype(np.uint8)
    size = speckle_size_px(img, np.ones(img.shape, bool))
    if axial is None:
        assert size is None
    else:
        assert size is not None and size[1] == pytest.approx(axial, abs=0.05)


def test_stage_breakdown_accounts_for_detect_and_restores_the_pipeline():
    """``benchmarks/detection.py --breakdown``: the top-level stages and "other" add up to the
    whole ``detect``, nested stages fit inside their parent, and the timed wrappers are gone
    afterwards (the detector is left as it was)."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location("_bench_detection_breakdown",
                                                  ROOT / "benchmarks" / "detection.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench
    spec.loader.exec_module(bench)
    modules = {"circle_pipeline": circle_pipeline, "cht_cir": cht_cir}
    before = {(m, f): getattr(modules[m], f) for _, m, f, _ in bench.BREAKDOWN_STAGES}
    bd = bench.stage_breakdown([f for f, _ in FRAMES[:3]])
    stages = {s["stage"]: s for s in bd["stages"]}
    top = [s for s in bd["stages"] if s["depth"] == 0 and s["stage"] != "total"]
    assert sum(s["ms_mean"] for s in top) == pytest.approx(stages["total"]["ms_mean"])
    assert stages["speckle size"]["ms_mean"] <= stages[
        "prepare (valid region, speckle, fill, blur)"]["ms_mean"]
    assert stages["vote budget (Canny)"]["ms_mean"] <= stages["Hough step"]["ms_mean"]
    assert stages["Hough step"]["ms_mean"] > 0 and stages["best-radius profiles"]["ms_mean"] > 0
    for (m, f), fn in before.items():
        assert getattr(modules[m], f) is fn
