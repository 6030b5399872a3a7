"""ATIR — Atlas-based Transformation and Iterative Registration (paper, Sec. II-B).

``register`` maps a generic CT atlas onto the patient seen by the RGB-D camera:

1. **Keypoint transform.** The landmarks found in the capture (left chest, right chest,
   navel, in B) and the same landmarks in the atlas give a similarity transform by Umeyama's
   closed form (rotation, translation and isotropic scale; ``scale: none`` fixes s = 1).
2. **ICP refinement.** The patient cloud (cropped to the keypoint-mapped atlas skin's bounding
   box plus ``crop_margin_m``, voxel-downsampled to ``voxel_size_m``) is aligned to points
   sampled over the atlas skin mesh (with the mesh normals) by point-to-plane ICP, coarse to
   fine over ``max_correspondence_m``. ``solver: anchored`` (default) keeps the landmark pairs
   in the cost with ``keypoint_weight`` (:mod:`.anchored_icp`): a generic atlas never has the
   patient's shape, and pure surface ICP slides along the nearly translation-invariant torso
   to trade that shape difference (≈ 6 mm along the body on the simulated phantom, from
   perfect data). ``solver: open3d`` runs Open3D's plain point-to-plane ICP, as in the paper.
   The scale stays the keypoint scale, or with ``scale: icp`` is refined with the pose.
3. **Checks.** Too few points, a degenerate or inconsistent landmark triangle, an implausible
   scale, low fitness, a large inlier RMSE, or an ICP that wandered far from the landmarks all
   raise :class:`~autobiopsy.errors.RegistrationFailed`.

Result: ``x_B = T_B^A · (s · x_A)`` (:class:`autobiopsy.model.RegistrationResult`).
``fitness`` is the fraction of the (cropped, downsampled) patient points that have an
atlas-skin point within the last correspondence distance, ``inlier_rmse_m`` their RMS
point-to-point distance, and ``keypoint_rmse_m`` the RMS residual of the keypoint
similarity (step 1).

``skin_patch`` maps the organ into B and keeps the capture points inside the organ's convex
footprint on the skin (see :mod:`.roi`), with outward normals facing the camera.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from autobiopsy import transforms as tf
from autobiopsy.context import BuildContext
from autobiopsy.errors import RegistrationFailed
from autobiopsy.model import (
    Atlas,
    Keypoints,
    Pose,
    RegistrationResult,
    RGBDCapture,
    SkinPatch,
)
from autobiopsy.plugins.registration.anchored_icp import anchored_icp
from autobiopsy.plugins.registration.cloud import (
    estimate_normals,
    sample_mesh,
    to_o3d,
    voxel_downsample,
)
from autobiopsy.plugins.registration.config import AtirConfig
from autobiopsy.plugins.registration.roi import footprint
from autobiopsy.plugins.registration.similarity import Similarity, collinearity, umeyama
from autobiopsy.stages import Registration

FloatArray = NDArray[np.float64]

__all__ = ["AtirConfig", "AtirRegistration", "cloud_in_base"]


def cloud_in_base(capture: RGBDCapture) -> FloatArray:
    """The capture's cloud points in B (transformed by ``camera_pose`` when the cloud is still
    in the camera frame). Raises :class:`RegistrationFailed` when that is impossible."""
    cloud = capture.cloud
    if cloud.frame == "B":
        return np.asarray(cloud.points, dtype=np.float64)
    if capture.camera_pose is not None and cloud.frame in ("C", capture.camera_pose.child):
        return capture.camera_pose.apply(cloud.points)
    raise RegistrationFailed(f"capture cloud is in frame {cloud.frame!r} and there is no "
                             "camera pose to bring it into B")


def _split_scaled(M: FloatArray) -> tuple[float, FloatArray, FloatArray]:
    """(σ, R, t) of a 4x4 ``[σR | t]``."""
    A = M[:3, :3]
    det = float(np.linalg.det(A))
    if det <= 0:
        raise RegistrationFailed("ICP produced a reflection or a collapsed transform")
    sigma = det ** (1.0 / 3.0)
    return sigma, tf.orthonormalize(A / sigma), M[:3, 3].copy()


class AtirRegistration(Registration):
    """The ``atir`` registration stage (keypoint similarity + point-to-plane ICP + organ ROI)."""

    config: AtirConfig

    def __init__(self, config: AtirConfig, context: BuildContext) -> None:
        super().__init__(config, context)

    # --- keypoint step --------------------------------------------------------------------
    def keypoint_similarity(self, keypoints: Keypoints, atlas: Atlas) -> Similarity:
        """Umeyama similarity from the atlas landmarks (A) onto the detected ones (B)."""
        cfg = self.config
        names = sorted(set(keypoints.positions) & set(atlas.keypoints))
        if len(names) < 3:
            raise RegistrationFailed(
                f"need 3 landmarks found in both the capture and the atlas, have {names} "
                f"(capture: {sorted(keypoints.positions)}, atlas: {sorted(atlas.keypoints)})")
        src = np.array([atlas.keypoints[n] for n in names])
        dst = np.array([keypoints.positions[n] for n in names])
        spread = min(collinearity(src), collinearity(dst))
        if spread < cfg.min_keypoint_spread:
            raise RegistrationFailed(f"landmarks are nearly collinear (spread {spread:.3f} < "
                                     f"{cfg.min_keypoint_spread})")
        try:
            sim = umeyama(src, dst, with_scale=cfg.scale != "none")
        except ValueError as exc:
            raise RegistrationFailed(f"keypoint transform: {exc}") from None
        if not cfg.min_scale <= sim.scale <= cfg.max_scale:
            raise RegistrationFailed(f"keypoint scale {sim.scale:.3f} outside "
                                     f"[{cfg.min_scale}, {cfg.max_scale}]")
        if sim.rmse > cfg.max_keypoint_rmse_m:
            raise RegistrationFailed(f"landmarks do not match the atlas: keypoint RMSE "
                                     f"{sim.rmse * 1e3:.1f} mm > "
                                     f"{cfg.max_keypoint_rmse_m * 1e3:.1f} mm")
        return sim

    # --- registration ---------------------------------------------------------------------
    def register(self, capture: RGBDCapture, keypoints: Keypoints,
                 atlas: Atlas) -> RegistrationResult:
        """Atlas-to-base registration; see the module docstring."""
        cfg = self.config
        if keypoints.frame != "B":
            raise RegistrationFailed(f"keypoints are in frame {keypoints.frame!r}, need B")
        sim = self.keypoint_similarity(keypoints, atlas)
        s0 = sim.scale
        T0 = sim.rigid_matrix()  # x_B = T0 · (s0 · x_A)

        rng = self.context.rng("atlas-skin")
        try:
            skin_a, skin_n = sample_mesh(atlas.skin.vertices, atlas.skin.triangles,
                                         cfg.atlas_points, rng)
        except ValueError as exc:
            raise RegistrationFailed(f"atlas skin: {exc}") from None
        target_pts = s0 * skin_a  # the scaled atlas frame A' (x_A' = s0 · x_A)

        patient = cloud_in_base(capture)
        skin_b0 = tf.apply(T0, target_pts)
        lo = skin_b0.min(axis=0) - cfg.crop_margin_m
        hi = skin_b0.max(axis=0) + cfg.crop_margin_m
        inside = np.all((patient >= lo) & (patient <= hi), axis=1)
        source_pts = voxel_downsample(patient[inside], cfg.voxel_size_m)
        if len(source_pts) < cfg.min_points:
            raise RegistrationFailed(f"only {len(source_pts)} patient points near the atlas "
                                     f"(need {cfg.min_points})")

        M0 = tf.inverse(T0)  # patient (B) -> scaled atlas (A')
        if cfg.solver == "anchored":
            names = sorted(set(keypoints.positions) & set(atlas.keypoints))
            try:
                out = anchored_icp(
                    source_pts, target_pts, skin_n, M0, cfg.max_correspondence_m,
                    landmarks_source=np.array([keypoints.positions[n] for n in names]),
                    landmarks_target=s0 * np.array([atlas.keypoints[n] for n in names]),
                    landmark_weight=cfg.keypoint_weight, with_scale=cfg.scale == "icp",
                    max_iterations=cfg.max_iterations, min_correspondences=cfg.min_points)
            except ValueError as exc:
                raise RegistrationFailed(f"ICP lost the surface: {exc}") from None
            M, iterations = out.transform, out.iterations
        else:
            M, iterations = self._open3d_icp(source_pts, target_pts, skin_n, M0)

        reg = o3d.pipelines.registration
        source, target = to_o3d(source_pts), to_o3d(target_pts, skin_n)
        final = reg.evaluate_registration(source, target, cfg.max_correspondence_m[-1], M)
        sigma, R, t = _split_scaled(M)
        scale = s0 / sigma
        transform = tf.make(R.T, -R.T @ t / sigma)
        result = RegistrationResult(
            transform=Pose(matrix=transform, parent="B", child="A"),
            scale=scale, fitness=float(final.fitness), inlier_rmse_m=float(final.inlier_rmse),
            iterations=iterations, keypoint_rmse_m=sim.rmse)
        self._check(result, keypoints, atlas)
        self.context.log.info(
            "atir: keypoint RMSE %.1f mm, scale %.3f, fitness %.3f, inlier RMSE %.2f mm, "
            "%d ICP iterations on %d points", 1e3 * sim.rmse, scale, result.fitness,
            1e3 * result.inlier_rmse_m, iterations, len(source_pts))
        return result

    def _open3d_icp(self, source_pts: FloatArray, target_pts: FloatArray,
                    target_normals: FloatArray, M: FloatArray) -> tuple[FloatArray, int]:
        """Plain Open3D point-to-plane ICP (``solver: open3d``), one iteration per call so the
        iterations are counted; with ``scale: icp`` a last point-to-point stage with scaling.
        Returns (source → target 4x4, iterations)."""
        cfg = self.config
        reg = o3d.pipelines.registration
        source, target = to_o3d(source_pts), to_o3d(target_pts, target_normals)
        if cfg.robust_kernel_m is not None:
            plane = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=cfg.robust_kernel_m))
        else:
            plane = reg.TransformationEstimationPointToPlane()
        one_step = reg.ICPConvergenceCriteria(max_iteration=1)
        iterations = 0

        def run_stage(dist: float, estimation: reg.TransformationEstimation) -> None:
            nonlocal M, iterations
            prev: tuple[float, float] | None = None
            for _ in range(cfg.max_iterations):
                res = reg.registration_icp(source, target, dist, M, estimation, one_step)
                iterations += 1
                if len(res.correspondence_set) < cfg.min_points:
                    raise RegistrationFailed(
                        f"ICP lost the surface: {len(res.correspondence_set)} correspondences "
                        f"within {dist * 1e3:.0f} mm (need {cfg.min_points})")
                M = np.asarray(res.transformation, dtype=np.float64).copy()
                now = (float(res.fitness), float(res.inlier_rmse))
                if prev is not None and all(
                    abs(a - b) <= cfg.relative_tolerance * max(abs(b), 1e-12)
                    for a, b in zip(now, prev, strict=True)
                ):
                    break
                prev = now

        for dist in cfg.max_correspondence_m:
            run_stage(dist, plane)
        if cfg.scale == "icp":
            run_stage(cfg.max_correspondence_m[-1],
                      reg.TransformationEstimationPointToPoint(with_scaling=True))
        return M, iterations

    def _check(self, result: RegistrationResult, keypoints: Keypoints, atlas: Atlas) -> None:
        cfg = self.config
        if not cfg.min_scale <= result.scale <= cfg.max_scale:
            raise RegistrationFailed(f"registered scale {result.scale:.3f} outside "
                                     f"[{cfg.min_scale}, {cfg.max_scale}]")
        if result.fitness < cfg.min_fitness:
            raise RegistrationFailed(f"ICP fitness {result.fitness:.3f} below "
                                     f"{cfg.min_fitness}")
        if result.inlier_rmse_m > cfg.max_inlier_rmse_m:
            raise RegistrationFailed(f"ICP inlier RMSE {result.inlier_rmse_m * 1e3:.1f} mm "
                                     f"above {cfg.max_inlier_rmse_m * 1e3:.1f} mm")
        names = sorted(set(keypoints.positions) & set(atlas.keypoints))
        mapped = result.map_points(np.array([atlas.keypoints[n] for n in names]))
        seen = np.array([keypoints.positions[n] for n in names])
        drift = float(np.sqrt(np.mean(np.sum((mapped - seen) ** 2, axis=1))))
        if drift > cfg.max_keypoint_drift_m:
            raise RegistrationFailed(f"ICP moved the atlas landmarks {drift * 1e3:.1f} mm "
                                     f"(RMS) from the detected ones (limit "
                                     f"{cfg.max_keypoint_drift_m * 1e3:.1f} mm)")

    # --- ROI ------------------------------------------------------------------------------
    def skin_patch(self, registration: RegistrationResult, atlas: Atlas,
                   capture: RGBDCapture, organ: str) -> SkinPatch:
        """Capture points (B) inside ``organ``'s convex footprint on the skin, with outward
        normals (facing the camera, or ``up_axis`` without a camera pose)."""
        cfg = self.config
        mesh = atlas.organs.get(organ)
        if mesh is None:
            raise RegistrationFailed(f"organ {organ!r} is not in atlas {atlas.name!r} "
                                     f"(has: {', '.join(sorted(atlas.organs)) or 'none'})")
        organ_b = registration.map_points(mesh.vertices)
        up = np.asarray(cfg.up_axis, dtype=np.float64)
        up /= np.linalg.norm(up)
        cam = capture.camera_pose
        direction = up
        if cfg.roi_direction == "camera" and cam is not None:
            direction = -cam.rotation[:, 2]
        try:
            fp = footprint(organ_b, direction)
        except ValueError as exc:
            raise RegistrationFailed(f"organ {organ!r}: {exc}") from None

        cloud = cloud_in_base(capture)
        # Select a little beyond the footprint so the normals at its edge see both sides.
        grow = cfg.patch_normal_radius_m - cfg.roi_margin_m
        q = fp.project(cloud)
        lo, hi = fp.vertices.min(axis=0) - grow, fp.vertices.max(axis=0) + grow
        box = np.flatnonzero((q[:, 0] >= lo[0]) & (q[:, 0] <= hi[0]) & (q[:, 1] >= lo[1])
                             & (q[:, 1] <= hi[1]) & (q[:, 2] >= fp.height_min))
        near = box[fp.signed_distance_uv(q[box, :2]) >= -grow]
        pts = voxel_downsample(cloud[near], cfg.patch_voxel_m)
        if len(pts) >= 3:
            if cam is not None:
                normals = estimate_normals(pts, cfg.patch_normal_radius_m, cam.translation)
            else:
                normals = estimate_normals(pts, cfg.patch_normal_radius_m, up,
                                           toward_is_point=False)
            keep = fp.contains(pts, cfg.roi_margin_m) & (np.linalg.norm(normals, axis=1) > 0.5)
            pts, normals = pts[keep], normals[keep]
        else:
            normals = np.zeros_like(pts)
        if len(pts) < cfg.min_patch_points:
            raise RegistrationFailed(
                f"the skin patch over {organ!r} has {len(pts)} points (need "
                f"{cfg.min_patch_points}): is the organ's footprint in the camera's view?")
        self.context.log.info("atir: %s patch of %d points over %.0f cm² of footprint", organ,
                              len(pts), 1e4 * fp.area_m2)
        return SkinPatch(organ=organ, points=pts, normals=normals)
