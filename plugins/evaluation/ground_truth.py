"""``ground-truth`` evaluator (simulation): the paper's targeting error — the minimum distance
from the target to the needle line — measured against the simulator's true needle and true
lesion, both in the tissue's current deformed state; and, after the needles, how the run's
perception compares with the truth (:meth:`GroundTruthEvaluator.assess`).

Honest matching: estimated lesions (clusters) are assigned to true lesions one to one
(:func:`match_lesions`, :func:`scipy.optimize.linear_sum_assignment` on centroid distance
within ``max_match_m``). A further estimate of a true lesion that is already matched is a
*duplicate*, an estimate with no true lesion within the bound a *false lesion*, a true lesion
no estimate was assigned to *missed*. An insertion into a false lesion is a result (``match =
false_lesion``, ``hit`` False, no error measured), not an exception; the ``assessment`` step
marks an insertion into a duplicate the same way once all estimates are known.

``hit`` (docs/report.md): the needle line passes inside the true lesion, i.e. its distance from
the lesion's centre is at most the lesion's radius.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from autobiopsy.devices import TrueLesion, World
from autobiopsy.errors import EvaluationFailed
from autobiopsy.model import (
    Atlas,
    Insertion,
    Lesion,
    LesionMatch,
    RegistrationResult,
    SurfaceMesh,
    TargetingResult,
    TruthSummary,
    UltrasoundFrame,
)
from autobiopsy.plugins.evaluation.config import GroundTruthConfig
from autobiopsy.stages import Evaluator

__all__ = ["GroundTruthConfig", "GroundTruthEvaluator", "liver_centroid_offset", "match_lesions",
           "point_line_distance", "solid_centroid"]


def point_line_distance(point: NDArray[np.float64], base: NDArray[np.float64],
                        axis: NDArray[np.float64]) -> float:
    """Distance (m) from ``point`` to the infinite line through ``base`` along ``axis`` (any
    non-zero length)."""
    a = axis / np.linalg.norm(axis)
    return float(np.linalg.norm(np.cross(point - base, a)))


def match_lesions(estimates: Sequence[Lesion], truths: Sequence[TrueLesion],
                  bound_m: float) -> list[LesionMatch]:
    """One-to-one assignment of estimated lesions to true lesions (both in B, metres).

    The assignment maximises the number of pairs whose centroid distance is at most
    ``bound_m`` and, among those, minimises their total distance
    (:func:`scipy.optimize.linear_sum_assignment` with pairs beyond the bound priced out).
    Every other estimate is a ``duplicate`` of the nearest true lesion within the bound (which
    is then necessarily matched to a closer or equally good estimate) or a ``false_lesion``;
    every unassigned true lesion is ``missed``.

    Returns:
        One row per estimate, in the order given, then one per missed true lesion.
    """
    n, m = len(estimates), len(truths)
    rows: list[LesionMatch | None] = [None] * n
    assigned: set[int] = set()
    if n and m:
        est = np.array([e.centroid for e in estimates])
        tru = np.array([t.center for t in truths])
        dist = np.linalg.norm(est[:, None, :] - tru[None, :, :], axis=2)
        within = dist <= bound_m
        # Beyond the bound a pair costs more than all allowed pairs together.
        cost = np.where(within, dist, 1.0 + n * m * bound_m)
        for i, j in zip(*linear_sum_assignment(cost), strict=True):
            if within[i, j]:
                rows[i] = LesionMatch(status="matched", estimate_label=estimates[i].label,
                                      true_label=truths[j].label,
                                      centroid_error_m=float(dist[i, j]),
                                      true_radius_m=truths[j].radius_m)
                assigned.add(int(j))
        for i in range(n):
            if rows[i] is None and within[i].any():
                j = int(np.argmin(np.where(within[i], dist[i], np.inf)))
                rows[i] = LesionMatch(status="duplicate", estimate_label=estimates[i].label,
                                      true_label=truths[j].label,
                                      centroid_error_m=float(dist[i, j]),
                                      true_radius_m=truths[j].radius_m)
    out = [r if r is not None else LesionMatch(status="false_lesion",
                                               estimate_label=estimates[i].label)
           for i, r in enumerate(rows)]
    out += [LesionMatch(status="missed", true_label=t.label, true_radius_m=t.radius_m)
            for j, t in enumerate(truths) if j not in assigned]
    return out


def solid_centroid(vertices: NDArray[np.float64],
                   triangles: NDArray[np.integer]) -> NDArray[np.float64]:
    """The centroid (3,) of the solid a closed triangle mesh bounds, in the vertices' frame and
    unit: the volume-weighted mean of the signed tetrahedra each triangle forms with the origin
    (the divergence theorem), so it does not depend on how densely a part of the surface is
    sampled — a generated mesh and a marching-cubes surface of the same organ agree, where their
    vertex means do not (4.6 mm apart for the simulated liver). The mesh must be closed and
    consistently oriented; one that encloses no volume (flat) gives the area-weighted mean of
    its triangles' centroids, and one without triangles its vertex mean."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles)
    if len(t) == 0:
        return np.asarray(v.mean(axis=0))
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    # translate to the vertex mean first: the same solid, better-conditioned products
    o = v.mean(axis=0)
    a, b, c = a - o, b - o, c - o
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if abs(vol.sum()) > 1e-9 * max(float(area.sum()), 1e-30) ** 1.5:
        return np.asarray(o + (vol[:, None] * (a + b + c)).sum(axis=0) / (4.0 * vol.sum()))
    return np.asarray(o + (area[:, None] * (a + b + c)).sum(axis=0) / (3.0 * area.sum()))


def liver_centroid_offset(registration: RegistrationResult, atlas: Atlas,
                          true_liver: SurfaceMesh) -> NDArray[np.float64]:
    """Registered minus true liver centroid (3,) in B, metres: the centroid of the solid the
    atlas liver's surface bounds, mapped by ``registration``, minus that of the true liver's
    surface (:func:`solid_centroid`). The registration is a similarity, so mapping the
    centroid is mapping the solid."""
    liver = atlas.organs["liver"]
    registered = registration.map_points(
        solid_centroid(liver.vertices, liver.triangles)[None, :])[0]
    return np.asarray(registered - solid_centroid(true_liver.vertices, true_liver.triangles))


class GroundTruthEvaluator(Evaluator):
    """Reads the simulated world's ground truth (evaluation only)."""

    config: GroundTruthConfig

    def _world(self) -> World:
        world = self.context.world
        if not isinstance(world, World):
            raise EvaluationFailed("the ground-truth evaluator needs a simulated world")
        return world

    def evaluate(self, insertion: Insertion, lesion: Lesion,
                 frames: list[UltrasoundFrame]) -> TargetingResult:
        """Targeting error of ``insertion`` aimed at ``lesion``: the true needle line's
        distance from the centre of the true lesion nearest to ``lesion`` (within
        ``max_match_m``), in the tissue as it is now. An estimate with no true lesion within
        the bound gives a ``false_lesion`` result (no error, not a hit).

        Raises:
            EvaluationFailed: no simulated world, no needle inserted, or no true lesions.
        """
        del frames
        world = self._world()
        needle = world.needle_truth()
        if needle is None:
            raise EvaluationFailed("no needle is inserted")
        truths = world.lesions_now()
        if not truths:
            raise EvaluationFailed("the world has no lesions")
        axis = needle.axis / np.linalg.norm(needle.axis)
        dists = [float(np.linalg.norm(t.center - lesion.centroid)) for t in truths]
        k = int(np.argmin(dists))
        if dists[k] > self.config.max_match_m:
            return TargetingResult(
                lesion_label=lesion.label, error_m=None, tip_error_m=None, needle_axis=axis,
                needle_point=needle.base, target_true=lesion.centroid, hit=False,
                method="ground-truth", match="false_lesion",
                note=(f"false lesion: the estimate is {dists[k] * 1e3:.1f} mm from every true "
                      f"lesion (bound {self.config.max_match_m * 1e3:.1f} mm)"))
        target = truths[k]
        error = point_line_distance(target.center, needle.base, needle.axis)
        return TargetingResult(
            lesion_label=lesion.label,
            error_m=error,
            tip_error_m=float(np.linalg.norm(needle.tip - target.center)),
            needle_axis=axis,
            needle_point=needle.base,
            target_true=target.center,
            hit=error <= target.radius_m,
            method="ground-truth",
            match="matched",
            true_label=target.label,
        )

    def assess(self, lesions: list[Lesion], registration: RegistrationResult | None,
               atlas: Atlas | None) -> TruthSummary:
        """Liver centroid error of ``registration`` (when it and the true liver are known)
        and the one-to-one matching of ``lesions`` to the true lesions at rest (see
        :func:`match_lesions`).

        Raises:
            EvaluationFailed: no simulated world.
        """
        world = self._world()
        offset: NDArray[np.float64] | None = None
        liver = world.organ_truth("liver")
        if registration is not None and atlas is not None and liver is not None \
                and "liver" in atlas.organs:
            offset = liver_centroid_offset(registration, atlas, liver)
        rows = match_lesions(lesions, world.lesions_truth(), self.config.max_match_m)
        return TruthSummary(
            liver_centroid_offset_m=offset,
            liver_centroid_error_m=None if offset is None else float(np.linalg.norm(offset)),
            liver_centroid_error_inplane_m=(None if offset is None
                                            else float(np.linalg.norm(offset[:2]))),
            liver_centroid_error_depth_m=None if offset is None else float(abs(offset[2])),
            match_bound_m=self.config.max_match_m,
            matches=rows,
            matched=sum(r.status == "matched" for r in rows),
            duplicates=sum(r.status == "duplicate" for r in rows),
            false_lesions=sum(r.status == "false_lesion" for r in rows),
            missed=sum(r.status == "missed" for r in rows),
        )
