"""``cht-cir``: Circle Hough Transform + circular-intensity rejection (paper, Section II-D).

A Hough circle of radius r is a lesion only if the mean intensity falls continuously as the
circle grows, ``I(r + 2δ) < I(r + δ) < I(r)`` (Eq. 4), where ``I(x)`` is the mean of the pixels
inside the circle of radius x (:mod:`.rings`). Speckle circles have about the same mean
inside and outside and fail the test half the time per inequality; echo rings (bright
circumference, ordinary interior) fail it because the ring around the disc is the bright part.

Writing ``a1`` for the mean of the ring ``[r, r + δ)`` and ``a2`` for ``[r + δ, r + 2δ)``,
``I(r + δ) < I(r)`` holds exactly when ``a1 < I(r)``, and ``I(r + 2δ) < I(r + δ)`` exactly when
``a2 < I(r + δ)``. The configurable minimum contrast is a margin on both: each ring must be
at least ``min_contrast_db`` darker than the disc it surrounds (``min_contrast_db = 0`` is the
paper's bare test). In hypoechoic mode the same test runs on the inverted signal, i.e. the
intensity must rise outward.

The drop must also be continuous from the centre: the inner disc ``d < inner_fraction·r`` must
not be darker than the rest of the circle by more than ``centre_tolerance_db``. An echo ring
(bright circumference, ordinary interior) that the Hough step circles at its outer edge has a
bright disc ``I(r)`` but a dark centre, and fails here.

The drop must also hold *all around* the circle: the rings are split into ``sectors`` angular
sectors, and at least ``min_sector_fraction`` of them must each be darker than the disc by
``sector_contrast_db`` (both rings). A circle sitting on a straight bright/dark boundary (the
edge of a shadow, of a scan line out of contact, of the imaged sector) passes the whole-ring
test but fails this one, since only the sectors on the dark side show a drop.

Circles that pass and overlap a stronger passing circle (centre inside it) are dropped, so a
lesion yields one detection per frame.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from autobiopsy.plugins.detection.hough import Candidate, CircleDetector, HoughConfig


class ChtCirConfig(HoughConfig):
    """Parameters of ``cht-cir``: the Hough step's (see :class:`HoughConfig`) plus the CIR test.

    Attributes:
        min_contrast_db: margin of the CIR inequalities, dB (grey levels · dynamic_range_db /
            255): each ring ``[r, r + δ)``, ``[r + δ, r + 2δ)`` must be at least this much
            darker (hyperechoic) or brighter (hypoechoic) than the disc inside it.
        min_valid_fraction: share of the rings (and of the disc) that must lie inside the
            imaged sector; circles straddling the sector border are rejected.
        inner_fraction: radius of the inner disc of the centre test, as a share of r (0: no
            centre test).
        centre_tolerance_db: how much darker than the ring ``[inner_fraction·r, r)`` the
            inner disc may be, dB.
        sectors: angular sectors of the all-around test (1: whole rings only).
        min_sector_fraction: share of the sectors that must show the drop.
        sector_contrast_db: margin each passing sector's rings must be below the discs, dB.
        suppress_overlaps: drop a passing circle whose centre lies inside a stronger one.
    """

    min_contrast_db: float = Field(default=2.0, ge=0.0)
    min_valid_fraction: float = Field(default=0.7, ge=0.0, le=1.0)
    inner_fraction: float = Field(default=0.5, ge=0.0, lt=1.0)
    centre_tolerance_db: float = Field(default=1.0, ge=0.0)
    sectors: int = Field(default=8, ge=1, le=64)
    min_sector_fraction: float = Field(default=0.75, ge=0.0, le=1.0)
    sector_contrast_db: float = Field(default=0.5, ge=0.0)
    suppress_overlaps: bool = True


def cir_margins(c: Candidate, delta: float) -> tuple[float, float]:
    """``(I(r) − a1, I(r + δ) − a2)`` in grey levels (NaN where a ring has no valid pixel)."""
    p = c.profile
    return (p.disc_mean(c.r) - p.annulus_mean(c.r, c.r + delta),
            p.disc_mean(c.r + delta) - p.annulus_mean(c.r + delta, c.r + 2.0 * delta))


def sector_passes(c: Candidate, delta: float, margin_grey: float,
                  min_valid_fraction: float) -> np.ndarray:
    """(S,) bool: sectors whose rings ``[r, r + δ)`` and ``[r + δ, r + 2δ)`` are both at least
    ``margin_grey`` below the discs ``I(r)`` and ``I(r + δ)`` and mostly valid."""
    p = c.profile
    a1 = p.sector_annulus_means(c.r, c.r + delta)
    a2 = p.sector_annulus_means(c.r + delta, c.r + 2.0 * delta)
    ok = p.sector_valid_fractions(c.r, c.r + 2.0 * delta) >= min_valid_fraction
    with np.errstate(invalid="ignore"):
        ok &= (p.disc_mean(c.r) - a1 >= margin_grey) & (p.disc_mean(c.r + delta) - a2
                                                         >= margin_grey)
    return ok


def passes_cir(c: Candidate, delta: float, min_contrast_grey: float,
               min_valid_fraction: float, min_sector_fraction: float = 0.0,
               sector_margin_grey: float = 0.0, inner_fraction: float = 0.0,
               centre_tolerance_grey: float = 0.0) -> bool:
    """The CIR test with margin ``min_contrast_grey`` (grey levels, > 0 strictly) on the whole
    rings, the centre test if ``inner_fraction > 0`` and, if ``min_sector_fraction > 0``, the
    all-around test on the profile's sectors."""
    p = c.profile
    if p.valid_fraction(0.0, c.r) < min_valid_fraction:
        return False
    if p.valid_fraction(c.r, c.r + 2.0 * delta) < min_valid_fraction:
        return False
    m1, m2 = cir_margins(c, delta)
    if not (np.isfinite(m1) and np.isfinite(m2)):
        return False
    margin = max(min_contrast_grey, 1e-9)
    if not (m1 >= margin and m2 >= margin):
        return False
    if inner_fraction > 0:
        inner = p.disc_mean(inner_fraction * c.r)
        rim = p.annulus_mean(inner_fraction * c.r, c.r)
        if not inner >= rim - centre_tolerance_grey:  # NaN fails too
            return False
    if min_sector_fraction <= 0 or p.n_sectors == 1:
        return True
    passed = sector_passes(c, delta, sector_margin_grey, min_valid_fraction)
    return bool(passed.sum() >= min_sector_fraction * p.n_sectors - 1e-9)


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

    def _sectors(self) -> int:
        return self.config.sectors

    def _keep(self, candidates: list[Candidate], delta: float) -> list[Candidate]:
        cfg = self.config
        grey_per_db = 255.0 / cfg.dynamic_range_db
        kept = [c for c in candidates
                if passes_cir(c, delta, cfg.min_contrast_db * grey_per_db,
                              cfg.min_valid_fraction, cfg.min_sector_fraction,
                              cfg.sector_contrast_db * grey_per_db, cfg.inner_fraction,
                              cfg.centre_tolerance_db * grey_per_db)]
        if cfg.suppress_overlaps and len(kept) > 1:
            strength = [min(cir_margins(c, delta)) for c in kept]
            kept = suppress_overlaps(kept, strength)
        return kept
