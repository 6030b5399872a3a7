"""``cht-cir``: Circle Hough Transform + circular-intensity rejection (paper, Section II-D).

A Hough circle of radius r is a lesion only if the mean intensity falls continuously as the
circle grows, ``I(r + 2δ) < I(r + δ) < I(r)`` (Eq. 4), where ``I(x)`` is the mean echo level
inside the circle of radius x (:mod:`.rings`, compared in dB). Speckle
circles have about the same level inside and outside and fail the test about half the time per
inequality.

Writing ``a1`` for the mean of the ring ``[r, r + δ)`` and ``a2`` for ``[r + δ, r + 2δ)``,
``I(r + δ) < I(r)`` holds exactly when ``a1 < I(r)``, and ``I(r + 2δ) < I(r + δ)`` exactly when
``a2 < I(r + δ)``. The configurable minimum contrast is a margin on both: each ring must be
at least ``min_contrast_db`` below the disc it surrounds (``min_contrast_db = 0`` is the
paper's bare test). In hypoechoic mode the same test runs with the sign flipped, i.e. the
intensity must rise outward.

Three refinements make the test hold up on simulated frames with speckle, echo clutter and
acoustic shadows:

* **All around** — the drop must hold in (almost) every direction: the circle is split into
  ``sectors`` angular sectors and, in at least ``min_sector_fraction`` of them, both rings
  must lie ``sector_contrast_db`` below the wedge of the disc inside them (Eq. 4 per
  direction). A circle on a straight bright/dark boundary (a shadow edge, scan lines out of
  contact, the sector border) shows the drop on one side only. Comparing each ring sector with
  its own wedge keeps attenuating lesions, whose lower half is darker than their top but
  still brighter than the shadow below. The sectors along the beam axis (within ±45° of the
  image's ±y) must pass in any case (``require_axial``): axial resolution is the sharpest
  (lateral blur and neighbouring shadows weaken the side sectors), the tissue above a lesion
  is untouched by its shadow, and a bright band left between two shadows has no drop above
  or below it.
* **From the centre** — the inner disc ``d < inner_fraction·r`` must not be darker than the
  rest of the circle by more than ``centre_tolerance_db``: an echo ring (bright
  circumference, ordinary interior) circled at its outer edge fails.
* **Refined circles** — candidates that pass the whole-ring inequalities with a reduced
  margin (``prescreen_fraction · min_contrast_db``) are re-fitted to the lesion edge found in
  every direction (:mod:`.refine`), and the test runs on the refined circle: Hough circles on
  attenuating lesions are often too large or off centre, which both weakens their contrast
  and misplaces the target. (The pre-screen also bounds the per-frame cost: only those
  candidates get refined and sector profiles, at most ``max_refined`` of them.) Accepted
  circles are refitted once more, locally, on a lightly denoised image (``fine_refine``,
  ``fine_sigma_mm``) for an unbiased centre and radius.
* **Best radius, one slot per lesion** — the Hough step places centres better than radii
  (a weak lesion's edge votes spread over a band of radii), so each Hough circle is
  pre-screened at the radius within ``radius_search`` of its own where its whole-ring margins
  are largest (:func:`best_radius`, one profile per candidate), and pre-screened circles whose
  centre lies inside a stronger one are dropped before the ``max_refined`` cap
  (``suppress_candidates``), so several circles on one strong lesion do not take every slot
  of the frame. When a refined circle fails, the refined centre at its best radius and then
  the pre-screened circle get the same test (``retest_alternatives``).
* **Inside the image** — the disc and rings must lie mostly (``min_valid_fraction``) inside
  the imaged sector.

Circles that pass and overlap a stronger passing circle (centre inside it) are dropped, so a
lesion yields one detection per frame.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from autobiopsy.plugins.detection.circle_pipeline import (
    Candidate,
    CircleDetector,
    Prepared,
    fine_image,
    hough_circles,
    make_candidate,
)
from autobiopsy.plugins.detection.config import ChtCirConfig
from autobiopsy.plugins.detection.refine import refine_circle
from autobiopsy.plugins.detection.rings import BIN_PX, RadialProfile, radial_profile


def cir_margins(prep: Prepared, c: Candidate, delta: float) -> tuple[float, float]:
    """``(I(r) − a1, I(r + δ) − a2)`` in signed dB (NaN where a ring has no valid pixel)."""
    p = c.profile
    return (float(prep.db(p.disc_mean(c.r)) - prep.db(p.annulus_mean(c.r, c.r + delta))),
            float(prep.db(p.disc_mean(c.r + delta))
                  - prep.db(p.annulus_mean(c.r + delta, c.r + 2.0 * delta))))


def sector_passes(prep: Prepared, c: Candidate, delta: float, margin_db: float,
                  min_valid_fraction: float) -> np.ndarray:
    """(S,) bool: sectors whose rings ``[r, r + δ)`` and ``[r + δ, r + 2δ)`` lie at least
    ``margin_db`` below the wedges ``d < r`` and ``d < r + δ`` of the same sector and are mostly
    valid."""
    p = c.profile
    # The four means per sector [w0, w1, a1, a2] in one pass over the profile's columns: the
    # same differences and quotients as RadialProfile.sector_means, elementwise.
    cols = [p._index(x) for x in (0.0, c.r, c.r + delta, c.r + 2.0 * delta)]
    hi_cols = [cols[1], cols[2], cols[2], cols[3]]
    lo_cols = [cols[0], cols[0], cols[1], cols[2]]
    n = p.counts[:, hi_cols] - p.counts[:, lo_cols]
    s = p.sums[:, hi_cols] - p.sums[:, lo_cols]
    means = prep.db(np.divide(s, n, out=np.full(n.shape, np.nan), where=n > 0))
    t = p.totals[:, cols[3]] - p.totals[:, cols[1]]
    valid = np.divide(p.counts[:, cols[3]] - p.counts[:, cols[1]], t, out=np.zeros(len(t)),
                      where=t > 0)
    ok = valid >= min_valid_fraction
    with np.errstate(invalid="ignore"):
        ok &= (means[:, 0] - means[:, 2] >= margin_db) & (means[:, 1] - means[:, 3] >= margin_db)
    return ok


def best_radius(prep: Prepared, x: float, y: float, r: float, delta: float, lo: float,
                hi: float, r_min: float, r_max: float) -> tuple[Candidate, float]:
    """The circle centred at (``x``, ``y``) (working pixels) whose radius, within
    ``[max(lo·r, r_min), min(hi·r, r_max)]``, gives the largest whole-ring CIR margin
    ``min(I(r) − a1, I(r + δ) − a2)`` (signed dB), with that margin (−inf, and radius ``r``,
    if no radius is valid). The candidate's profile (whole rings) reaches the largest radius.

    The Hough step places centres well but, in speckle, often misjudges radii (the edge votes
    of a low-contrast lesion spread over a band of radii): one radial profile out to the
    largest radius gives the margins at every radius at once, so a candidate is pre-screened
    at its best radius rather than at the accumulator's."""
    a, b = max(lo * r, r_min), max(min(hi * r, r_max), r)
    prof = radial_profile(prep.level, prep.valid, (x, y), b + 2.0 * delta)
    s, n = prof.sums[0], prof.counts[0]
    d = max(round(delta / BIN_PX), 1)
    k = np.arange(max(round(a / BIN_PX), 1), min(round(b / BIN_PX), len(s) - 1 - 2 * d) + 1)
    if k.size == 0:
        return Candidate(x, y, r, prof), float("-inf")
    with np.errstate(divide="ignore", invalid="ignore"):
        disc0, disc1 = s[k] / n[k], s[k + d] / n[k + d]
        ring1 = (s[k + d] - s[k]) / (n[k + d] - n[k])
        ring2 = (s[k + 2 * d] - s[k + d]) / (n[k + 2 * d] - n[k + d])
        m = np.minimum(prep.db(disc0) - prep.db(ring1), prep.db(disc1) - prep.db(ring2))
    m = np.where(np.isfinite(m), m, -np.inf)
    i = int(np.argmax(m))
    return Candidate(x, y, float(k[i] * BIN_PX), prof), float(m[i])


def best_radii(prep: Prepared, circles: list[tuple[float, float, float]], delta: float,
               lo: float, hi: float, r_min: float, r_max: float
               ) -> list[tuple[Candidate, float]]:
    """:func:`best_radius` of every circle (x, y, r) (working pixels): the same candidates and
    margins, bit for bit, with one radial profile per circle but the margins of all circles
    at all their radii computed in one vectorised pass (a frame's dozen Hough circles
    otherwise pay a dozen rounds of small array operations)."""
    if not circles:
        return []
    d = max(round(delta / BIN_PX), 1)
    profs: list[RadialProfile] = []
    k0 = np.empty(len(circles), np.intp)
    k1 = np.empty(len(circles), np.intp)
    for i, (x, y, r) in enumerate(circles):
        a, b = max(lo * r, r_min), max(min(hi * r, r_max), r)
        prof = radial_profile(prep.level, prep.valid, (x, y), b + 2.0 * delta)
        profs.append(prof)
        k0[i] = max(round(a / BIN_PX), 1)
        k1[i] = min(round(b / BIN_PX), prof.sums.shape[1] - 1 - 2 * d)
    width = max(p.sums.shape[1] for p in profs)
    s = np.full((len(profs), width), np.nan)
    n = np.full((len(profs), width), np.nan)
    for i, p in enumerate(profs):
        s[i, : p.sums.shape[1]] = p.sums[0]
        n[i, : p.counts.shape[1]] = p.counts[0]
    span = int(max((k1 - k0).max(), 0)) + 1
    k = k0[:, None] + np.arange(span)[None, :]
    used = k <= k1[:, None]
    k = np.where(used, k, np.minimum(k0, k1)[:, None])  # any in-range index, masked below
    k = np.maximum(k, 0)

    def at(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return np.take_along_axis(a, idx, axis=1)

    with np.errstate(divide="ignore", invalid="ignore"):
        disc0, disc1 = at(s, k) / at(n, k), at(s, k + d) / at(n, k + d)
        ring1 = (at(s, k + d) - at(s, k)) / (at(n, k + d) - at(n, k))
        ring2 = (at(s, k + 2 * d) - at(s, k + d)) / (at(n, k + 2 * d) - at(n, k + d))
        m = np.minimum(prep.db(disc0) - prep.db(ring1), prep.db(disc1) - prep.db(ring2))
    m = np.where(np.isfinite(m) & used, m, -np.inf)
    best = np.argmax(m, axis=1)
    out: list[tuple[Candidate, float]] = []
    for i, ((x, y, r), prof) in enumerate(zip(circles, profs, strict=True)):
        if k1[i] < k0[i]:
            out.append((Candidate(x, y, r, prof), float("-inf")))
        else:
            j = int(best[i])
            out.append((Candidate(x, y, float(k[i, j] * BIN_PX), prof), float(m[i, j])))
    return out


def passes_cir(prep: Prepared, c: Candidate, delta: float, cfg: ChtCirConfig) -> bool:
    """The whole CIR test of :mod:`this module <autobiopsy.plugins.detection.cht_cir>`."""
    p = c.profile
    if p.valid_fraction(0.0, c.r) < cfg.min_valid_fraction:
        return False
    if p.valid_fraction(c.r, c.r + 2.0 * delta) < cfg.min_valid_fraction:
        return False
    m1, m2 = cir_margins(prep, c, delta)
    margin = max(cfg.min_contrast_db, 1e-9)
    if not (m1 >= margin and m2 >= margin):  # NaN fails too
        return False
    if cfg.inner_fraction > 0:
        inner = prep.db(p.disc_mean(cfg.inner_fraction * c.r))
        rim = prep.db(p.annulus_mean(cfg.inner_fraction * c.r, c.r))
        if not inner >= rim - cfg.centre_tolerance_db:
            return False
    if cfg.min_sector_fraction <= 0 or p.n_sectors == 1:
        return True
    passed = sector_passes(prep, c, delta, cfg.sector_contrast_db, cfg.min_valid_fraction)
    if cfg.require_axial and not passed[axial_sectors(p.n_sectors)].all():
        return False
    return bool(passed.sum() >= cfg.min_sector_fraction * p.n_sectors - 1e-9)


@lru_cache(maxsize=8)
def axial_sectors(n_sectors: int) -> np.ndarray:
    """Indices of the sectors whose middle lies within 45° of −y (towards the probe) or +y
    (along the beam)."""
    mids = -np.pi + (np.arange(n_sectors) + 0.5) * (2.0 * np.pi / n_sectors)
    off = np.abs(np.abs(mids) - np.pi / 2.0)
    out = np.flatnonzero(off <= np.pi / 4.0 + 1e-9)
    out.setflags(write=False)
    return out


def distinct_circles(circles: list[tuple[float, float, float]], overlap: float
                     ) -> list[tuple[float, float, float]]:
    """Hough circles (x, y, r), strongest first, without those whose centre lies within
    ``overlap`` × the radius of a stronger kept one (the larger of the two radii)."""
    out: list[tuple[float, float, float]] = []
    for x, y, r in circles:
        if all((x - kx) ** 2 + (y - ky) ** 2 >= (overlap * max(r, kr)) ** 2
               for kx, ky, kr in out):
            out.append((x, y, r))
    return out


def suppress_overlaps(kept: list[Candidate], strength: list[float]) -> list[Candidate]:
    """Greedy suppression: strongest first, drop circles whose centre lies inside a kept one."""
    order = np.argsort(-np.asarray(strength), kind="stable")
    out: list[Candidate] = []
    for i in order:
        c = kept[int(i)]
        if all((c.x - k.x) ** 2 + (c.y - k.y) ** 2 >= max(c.r, k.r) ** 2 for k in out):
            out.append(c)
    return out


class ChtCirDetector(CircleDetector):
    """Hough circles that pass the circular-intensity rejection test."""

    config: ChtCirConfig

    def _keep(self, prep: Prepared, candidates: list[Candidate],
              delta: float) -> list[Candidate]:
        cfg = self.config
        kept = []
        pre = cfg.prescreen_fraction * cfg.min_contrast_db
        screened: list[tuple[float, Candidate]] = []
        r_min, r_max = self._radius_range(prep)
        for c in candidates:
            m1, m2 = cir_margins(prep, c, delta)
            if m1 >= pre and m2 >= pre:  # pre-screen on the whole rings (NaN fails)
                screened.append((min(m1, m2), c))
        # Bounded work per frame: only the max_refined strongest are refined and tested.
        screened.sort(key=lambda mc: -mc[0])
        if cfg.suppress_candidates:  # one slot per lesion: duplicates of it lose theirs
            distinct: list[tuple[float, Candidate]] = []
            for m, c in screened:
                if all((c.x - k.x) ** 2 + (c.y - k.y) ** 2 >= max(c.r, k.r) ** 2
                       for _, k in distinct):
                    distinct.append((m, c))
            screened = distinct
        for _, c in screened[: cfg.max_refined]:
            c2 = self._refined(prep, c, delta)
            if passes_cir(prep, c2, delta, cfg):
                kept.append(c2)
            elif cfg.retest_alternatives:
                alt = self._alternative(prep, c, c2, delta, r_min, r_max)
                if alt is not None:
                    kept.append(alt)
        if cfg.suppress_overlaps and len(kept) > 1:
            kept = suppress_overlaps(kept, [min(cir_margins(prep, c, delta)) for c in kept])
        if kept and cfg.refine and cfg.fine_refine:
            fine = fine_image(prep, prep.lengths.fine_sigma_px)
            kept = [self._fine(prep, c, delta, fine) for c in kept]
        return kept

    def _candidates(self, prep: Prepared) -> list[Candidate]:
        """The Hough circles, each at its best radius (:func:`best_radius`) when
        ``radius_search`` is set, with whole-ring profiles."""
        cfg = self.config
        if not cfg.radius_search:
            return super()._candidates(prep)
        delta = prep.lengths.delta_px / prep.scale
        lo, hi = cfg.radius_search
        r_min, r_max = self._radius_range(prep)
        circles = hough_circles(prep, cfg)
        if cfg.hough_overlap is not None:
            circles = distinct_circles(circles, cfg.hough_overlap)
        return [c for c, _ in best_radii(prep, circles, delta, lo, hi, r_min, r_max)]

    @staticmethod
    def _radius_range(prep: Prepared) -> tuple[float, float]:
        """The searched radius range in working pixels."""
        px = prep.lengths
        return px.min_radius_px / prep.scale, px.max_radius_px / prep.scale

    def _alternative(self, prep: Prepared, c: Candidate, c2: Candidate, delta: float,
                     r_min: float, r_max: float) -> Candidate | None:
        """When the refined circle ``c2`` of the pre-screened ``c`` fails the test: the first
        of (``c2``'s centre at its best radius within −20 %…+25 %, ``c`` as pre-screened)
        that passes, else None. On a weak lesion in speckle the edge refit can pick a wrong
        edge (and shrink or shift the circle), while the Hough centre at its best radius was
        right: both hypotheses get the same whole test (at most two extra profiles per
        refined candidate)."""
        cfg = self.config
        r3 = best_radius(prep, c2.x, c2.y, c2.r, delta, 0.8, 1.25, r_min, r_max)[0].r
        for x, y, r in ((c2.x, c2.y, r3), (c.x, c.y, c.r)):
            c3 = make_candidate(prep, x, y, r, delta, cfg.sectors)
            if passes_cir(prep, c3, delta, cfg):
                return c3
        return None

    def _fine(self, prep: Prepared, c: Candidate, delta: float,
              fine: np.ndarray) -> Candidate:
        """The accepted ``c`` re-fitted locally (radius within −20 %…+25 %) on ``fine``."""
        fit = refine_circle(fine, prep.valid, c.x, c.y, c.r, prep.sign,
                            self.config.refine_directions, lo=0.8, hi=1.25,
                            r_max=prep.lengths.max_radius_px / prep.scale)
        return c if fit is None else make_candidate(prep, *fit, delta)

    def _refined(self, prep: Prepared, c: Candidate, delta: float) -> Candidate:
        """``c`` re-fitted to the lesion edge (if enabled and plausible), with sector
        profiles."""
        cfg = self.config
        fit = (refine_circle(prep.level, prep.valid, c.x, c.y, c.r, prep.sign,
                             cfg.refine_directions, r_max=prep.lengths.max_radius_px / prep.scale)
               if cfg.refine else None)
        x, y, r = fit if fit is not None else (c.x, c.y, c.r)
        return make_candidate(prep, x, y, r, delta, cfg.sectors)
