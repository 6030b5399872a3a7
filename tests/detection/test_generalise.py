"""The parts of ``cht-cir`` that carry it onto the external set's weak and crowded lesions
(issue 13, item 2): the pre-screen at each Hough circle's best radius, one refinement slot per
lesion, and the retest of a failed refit. Each is checked on the shipped PyMUST frames whose
lesion it recovers (``docs/results.md``: "Where it fails, and why"), and on a synthetic disc."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import autobiopsy
from autobiopsy.errors import ConfigError
from autobiopsy.model import UltrasoundFrame
from autobiopsy.plugins.detection.cht_cir import best_radii, best_radius, cir_margins
from autobiopsy.plugins.detection.circle_pipeline import hough_circles, make_candidate, prepare
from tests.detection import synth

SET = Path(__file__).resolve().parents[2] / "datasets" / "us_pymust"
SPACING = (0.2, 0.2)


def shipped(index: int) -> tuple[UltrasoundFrame, list[dict]]:
    rec = json.loads((SET / f"frame_{index:03d}.json").read_text())
    img = cv2.imread(str(SET / f"frame_{index:03d}.png"), cv2.IMREAD_GRAYSCALE)
    bright = [les for les in rec["lesions"]
              if les["polarity"] == "hyperechoic" and les["diameter_mm"] >= 10.0]
    return UltrasoundFrame(image=img, spacing_mm=SPACING, index=index), bright


def found(det, index: int) -> int:
    """Bright ≥ 10 mm lesions of shipped frame ``index`` that ``det`` finds (centre within
    0.5·r + 1 mm)."""
    f, lesions = shipped(index)
    dets = det.detect(f)
    return sum(any(np.hypot(*(d.center_px - np.asarray(les["center_px"])))
                   <= 0.5 * les["radius_px"] + 1.0 / SPACING[0] for d in dets)
               for les in lesions)


def test_best_radius_recovers_a_misjudged_hough_radius():
    """A +8 dB disc of 8 mm radius in speckle, candidate at its centre with 65 % of its radius:
    the best radius lies within 10 % of the disc's, with a larger margin than the given one."""
    db = synth.speckle_db(5)
    cx, cy, r_px = 256.0, 240.0, 40.0
    db[synth.disc_mask(cx, cy, r_px)] += 8.0
    img = synth.to_image(db)
    det = autobiopsy.create("detector", "cht-cir")
    prep = prepare(img, det.config, SPACING)
    delta = prep.lengths.delta_px / prep.scale
    wx, wy = prep.to_work(cx, cy)
    c = make_candidate(prep, wx, wy, 0.65 * r_px / prep.scale, delta)
    best, m = best_radius(prep, wx, wy, c.r, delta, 0.6, 1.8,
                          prep.lengths.min_radius_px / prep.scale,
                          prep.lengths.max_radius_px / prep.scale)
    assert best.r * prep.scale == pytest.approx(r_px, rel=0.1)
    assert min(cir_margins(prep, best, delta)) == pytest.approx(m)
    assert m > min(cir_margins(prep, c, delta)) + 1.0


@pytest.mark.parametrize("polarity", ["hyperechoic", "hypoechoic"])
def test_best_radii_are_best_radius_of_each_circle(polarity):
    """The batched pre-screen gives each Hough circle of a shipped frame (and circles off the
    image or at its corner) the same radius, margin and profile as :func:`best_radius`."""
    det = autobiopsy.create("detector", "cht-cir", polarity=polarity)
    f, _ = shipped(3)
    prep = prepare(f.image, det.config, SPACING)
    delta = prep.lengths.delta_px / prep.scale
    lo, hi = prep.lengths.min_radius_px / prep.scale, prep.lengths.max_radius_px / prep.scale
    circles = hough_circles(prep, det.config) + [(2.0, 3.0, 6.0), (300.0, 10.0, 8.0),
                                                  (128.0, 128.0, 0.1)]
    assert len(circles) > 6
    batch = best_radii(prep, circles, delta, 0.6, 1.8, lo, hi)
    for (x, y, r), (c, m) in zip(circles, batch, strict=True):
        one, m1 = best_radius(prep, x, y, r, delta, 0.6, 1.8, lo, hi)
        assert (c.x, c.y, c.r) == (one.x, one.y, one.r)
        assert m == m1
        assert np.array_equal(c.profile.sums, one.profile.sums)
    assert best_radii(prep, [], delta, 0.6, 1.8, lo, hi) == []


@pytest.mark.parametrize(("switch", "frames"), [
    ("radius_search", (18,)),  # Hough radius 3 mm on a 5 mm-radius +6 dB lesion
    ("suppress_candidates", (3,)),  # a stronger lesion's circles took the 3 slots
    ("retest_alternatives", (9, 19)),  # the edge refit shrank/shifted a +6 dB lesion
])
def test_each_part_recovers_its_lesions(switch, frames):
    on = autobiopsy.create("detector", "cht-cir")
    off_value: object = None if switch == "radius_search" else False
    off = autobiopsy.create("detector", "cht-cir", **{switch: off_value})
    n = sum(len(shipped(i)[1]) for i in frames)
    assert sum(found(on, i) for i in frames) == n
    assert sum(found(off, i) for i in frames) < n


@pytest.mark.parametrize("bad", [(0.0, 1.5), (1.2, 1.8), (0.6, 0.9)])
def test_radius_search_must_bracket_the_hough_radius(bad):
    with pytest.raises(ConfigError, match="radius_search must be"):
        autobiopsy.create("detector", "cht-cir", radius_search=bad)
