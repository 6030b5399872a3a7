"""Parameters of this package's detectors, in a module of their own: ``autobiopsy validate``
imports these without OpenCV."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from autobiopsy.model import Config


class HoughConfig(Config):
    """Parameters of the Hough step (shared by ``hough`` and ``cht-cir``).

    Attributes:
        polarity: ``hyperechoic`` finds lesions brighter than their surroundings (the paper's
            targets); ``hypoechoic`` finds darker ones (intensity rising outward).
        work_spacing_mm: pixel size of the working resolution, mm: the frame is
            area-downsampled by ``round(work_spacing_mm / spacing)`` (1 to 4) before the Hough
            step (speckle averaging, and a cheaper Hough).
        downsample: the downsampling factor itself (None: from ``work_spacing_mm``).
        blur_speckles: Gaussian denoising σ as a multiple of the speckle size measured in the
            frame (:func:`.scale.speckle_size_px`), clamped to ``blur_sigma_range_mm``. None:
            ``blur_sigma_mm``.
        blur_sigma_mm: denoising σ, mm, when ``blur_speckles`` is None or the speckle cannot
            be measured.
        blur_sigma_range_mm: (min, max) of the speckle-derived σ, mm.
        blur_sigma_px: denoising σ override, frame pixels (0: no blur; None: as above).
        method: ``gradient`` (cv2.HOUGH_GRADIENT) or ``gradient_alt`` (cv2.HOUGH_GRADIENT_ALT).
        dp: inverse accumulator resolution (1: accumulator at the working resolution).
        min_dist_mm: minimum distance between circle centres, mm (``min_dist_px``: frame
            pixels, overrides).
        param1: Canny upper threshold on the denoised signal, grey levels.
        param2: accumulator threshold (votes) for ``gradient``; circle perfectness in (0, 1]
            for ``gradient_alt``.
        min_radius_mm, max_radius_mm: radius range searched, mm (5–20 mm lesions have radii
            2.5–10 mm). ``min_radius_px``, ``max_radius_px``: the same in frame pixels,
            overriding the millimetres when set.
        max_candidates: at most this many Hough circles (strongest first) are examined.
        max_edge_fraction: bound on the Hough step's work (``gradient`` method): when more
            than this share of the Hough image's pixels are Canny edges at ``param1`` (frames
            full of texture or circle-like structures), ``param2`` is scaled up by the excess
            ratio (1: never).
        hough_spacing_mm: pixel size of the Hough step's image, mm: the denoised working
            image is area-downsampled by ``round(hough_spacing_mm / working pixel)`` (1 to 4)
            for the Hough step alone (the profiles, the CIR test and the refinements stay on
            the working grid). The Hough step's work grows with its edge pixels and its radius
            range in pixels, so a coarser grid bounds it; its pixel must stay well below the
            smallest radius searched (0.8 mm against 2 mm: 2.5 pixels). None: the working grid.
            ``param1`` and ``param2`` are given for the working grid and scaled to the Hough
            grid (a gradient per pixel grows with the pixel size, a circle's edge pixels and
            votes shrink with it); ``max_edge_fraction`` is a share of the Hough image.
        hough_factor: the Hough step's downsampling factor itself (None: from
            ``hough_spacing_mm``).
        delta_mm: ring step δ, mm: the CIR rings and the surround ring ``[r + δ, r + 2δ)``
            used for the score and the adaptive I0 (``delta_px``: frame pixels, overrides).
        dynamic_range_db: dB spanned by grey levels 0–255 (log compression), to express
            contrasts in dB.
        i0: threshold I0 on the denoised image, grey levels: a target pixel must be brighter
            (hyperechoic) or darker (hypoechoic) than this. None: adaptive,
            ``ring + i0_fraction·(circle − ring)`` from the denoised means of the circle and of
            its surround ring.
        i0_fraction: position of the adaptive I0 between the surround level (0) and the
            circle's level (1). The default −1 keeps the whole disc except pixels darker than
            the surround by more than the lesion's contrast: attenuating targets are darker
            in their lower half, and a threshold between the two levels (0.5) would keep their
            top only and lift the 3-D centroid by 1–2 mm.
        fine_sigma_mm: Gaussian σ (mm) of the light denoising of the image the I0 threshold is
            applied to (and, in ``cht-cir``, of the final circle refinement);
            ``fine_sigma_px``: frame pixels, overrides.
        pixel_stride: keep every ``pixel_stride``-th target pixel along x and y (1: all).
        profile_domain: what the radial profiles average: the denoised signal (``smoothed``),
            unblurred grey levels (``db``) or unblurred echo power (``power``).
    """

    polarity: Literal["hyperechoic", "hypoechoic"] = "hyperechoic"
    work_spacing_mm: float = Field(default=0.4, gt=0.0, le=2.0)
    downsample: int | None = Field(default=None, ge=1, le=4)
    blur_speckles: float | None = Field(default=1.6, gt=0.0, le=10.0)
    blur_sigma_mm: float = Field(default=2.0, ge=0.0, le=20.0)
    blur_sigma_range_mm: tuple[float, float] = (1.6, 4.0)
    blur_sigma_px: float | None = Field(default=None, ge=0.0, le=200.0)
    method: Literal["gradient", "gradient_alt"] = "gradient"
    dp: float = Field(default=1.0, ge=1.0, le=4.0)
    min_dist_mm: float = Field(default=4.0, gt=0.0, le=100.0)
    min_dist_px: float | None = Field(default=None, gt=0.0)
    param1: float = Field(default=25.0, gt=0.0)
    param2: float = Field(default=10.0, gt=0.0)
    min_radius_mm: float = Field(default=2.0, gt=0.0, le=100.0)
    max_radius_mm: float = Field(default=12.0, gt=0.0, le=100.0)
    min_radius_px: float | None = Field(default=None, ge=2.0)
    max_radius_px: float | None = Field(default=None, gt=0.0)
    max_candidates: int = Field(default=12, ge=1)
    max_edge_fraction: float = Field(default=0.03, gt=0.0, le=1.0)
    hough_spacing_mm: float | None = Field(default=None, gt=0.0, le=4.0)
    hough_factor: int | None = Field(default=None, ge=1, le=4)
    delta_mm: float = Field(default=1.6, gt=0.0, le=20.0)
    delta_px: float | None = Field(default=None, gt=0.0)
    dynamic_range_db: float = Field(default=50.0, gt=0.0)
    i0: float | None = Field(default=None, ge=0.0, le=255.0)
    i0_fraction: float = Field(default=-1.0, ge=-1.0, le=1.0)
    fine_sigma_mm: float = Field(default=0.6, ge=0.0, le=20.0)
    fine_sigma_px: float | None = Field(default=None, ge=0.0)
    pixel_stride: int = Field(default=1, ge=1)
    profile_domain: Literal["smoothed", "db", "power"] = "smoothed"

    @model_validator(mode="after")
    def _ranges(self) -> HoughConfig:
        if self.max_radius_mm <= self.min_radius_mm:
            raise ValueError("max_radius_mm must exceed min_radius_mm")
        if (self.min_radius_px is not None and self.max_radius_px is not None
                and self.max_radius_px <= self.min_radius_px):
            raise ValueError("max_radius_px must exceed min_radius_px")
        lo, hi = self.blur_sigma_range_mm
        if not 0.0 <= lo <= hi:
            raise ValueError("blur_sigma_range_mm must be (min, max) with 0 <= min <= max")
        if self.method == "gradient_alt" and self.param2 > 1.0:
            raise ValueError("param2 is a circle perfectness in (0, 1] for gradient_alt")
        return self


class ChtCirConfig(HoughConfig):
    """Parameters of ``cht-cir``: the Hough step's (see :class:`HoughConfig`) plus the CIR test.

    Attributes:
        min_contrast_db: margin of the CIR inequalities on the whole rings, dB: each ring
            ``[r, r + δ)``, ``[r + δ, r + 2δ)`` must be at least this much below (hyperechoic)
            or above (hypoechoic) the disc inside it.
        min_valid_fraction: share of the disc and of the rings that must lie inside the imaged
            sector.
        inner_fraction: radius of the inner disc of the centre test, as a share of r (0: no
            centre test).
        centre_tolerance_db: how much darker than the ring ``[inner_fraction·r, r)`` the inner
            disc may be, dB.
        sectors: angular sectors of the all-around test (1: whole rings only).
        min_sector_fraction: share of the sectors that must show the drop.
        sector_contrast_db: margin of the per-sector inequalities, dB.
        require_axial: the sectors along the beam axis (±y ± 45°) must pass.
        prescreen_fraction: share of ``min_contrast_db`` a Hough circle needs on the whole
            rings to be refined and tested at all.
        refine: re-fit candidates to the lesion edge before the test (:mod:`.refine`).
        refine_directions: edge directions sampled by the refinement.
        fine_refine: refit the accepted circles locally on the lightly denoised image
            (``fine_sigma_mm``). The wide Hough blur, which keeps the first refinement robust
            in speckle, smears the lower edge of attenuating lesions and biases their circle
            up; this pass puts it back.
        max_refined: at most this many pre-screened candidates (largest whole-ring margin
            first) are refined and tested per frame: bounds the work on frames full of
            circle-like structures.
        suppress_overlaps: drop a passing circle whose centre lies inside a stronger one.
        radius_search: (lo, hi): each Hough circle is pre-screened at the radius in
            ``[lo·r, hi·r]`` (within the searched radius range) where its whole-ring margins
            are largest (:func:`.cht_cir.best_radius`); None: at the Hough radius.
        suppress_candidates: before the ``max_refined`` cap, drop a pre-screened candidate
            whose centre lies inside a stronger one (non-maximum suppression at the
            candidates' own radii, so mm-scaled): several Hough circles on one strong lesion
            no longer take every refinement slot of a frame.
        retest_alternatives: when a refined circle fails the test, test the refined centre
            at its best radius (−20 %…+25 %) and then the pre-screened Hough circle, and keep
            the first that passes (:meth:`.cht_cir.ChtCirDetector._alternative`).
        hough_overlap: before the best-radius profiles, drop a Hough circle whose centre lies
            within this multiple of the larger radius of a stronger one (dimensionless, so
            mm-scaled; None: keep all, the default). Saves profiles on frames with several
            circles per structure; measured, it loses a few lesions at no noise and at high
            noise on the project's simulator (``docs/results.md``), hence off.
    """

    min_contrast_db: float = Field(default=2.5, ge=0.0)
    min_valid_fraction: float = Field(default=0.7, ge=0.0, le=1.0)
    inner_fraction: float = Field(default=0.5, ge=0.0, lt=1.0)
    centre_tolerance_db: float = Field(default=1.0, ge=0.0)
    sectors: int = Field(default=8, ge=1, le=64)
    min_sector_fraction: float = Field(default=0.625, ge=0.0, le=1.0)
    sector_contrast_db: float = Field(default=1.5, ge=0.0)
    require_axial: bool = True
    prescreen_fraction: float = Field(default=0.75, ge=0.0, le=1.0)
    refine: bool = True
    refine_directions: int = Field(default=12, ge=6, le=64)
    fine_refine: bool = True
    max_refined: int = Field(default=3, ge=1, le=64)
    suppress_overlaps: bool = True
    radius_search: tuple[float, float] | None = (0.6, 1.8)
    suppress_candidates: bool = True
    retest_alternatives: bool = True
    hough_overlap: float | None = Field(default=None, gt=0.0, le=2.0)

    @model_validator(mode="after")
    def _radius_search(self) -> ChtCirConfig:
        if self.radius_search is not None:
            lo, hi = self.radius_search
            if not 0.0 < lo <= 1.0 <= hi:
                raise ValueError("radius_search must be (lo, hi) with 0 < lo <= 1 <= hi")
        return self
