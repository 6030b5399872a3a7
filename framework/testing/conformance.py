"""Conformance checks a plugin author runs from their own tests.

Modelled on scikit-learn's ``check_estimator``: :func:`iter_checks` yields named checks for a
component, :func:`check_component` runs them all and raises :class:`ConformanceError` listing
every failure. What is checked, per kind:

- every kind: the Config's defaults construct (or the given params validate); the factory
  returns an instance of the kind's base class; the constructor opens no device and touches no
  world (a tripwire world raises on any use);
- devices: not connected after construction; a call before ``connect()`` raises
  ``DeviceDisconnected``; ``connect``/``close`` are idempotent; context-manager use
  (needs ``context`` with a real world for simulated devices);
- detector: outputs are lists of :class:`Detection` inside the image; same seed, same output;
  a frame without a lesion and a tiny frame raise nothing but ``DetectionFailed``;
- clusterer: labels (N,) int with -1 for noise; lesions near the true blob centres in metres
  (a unit check); same output twice; empty input gives no lesions or ``ClusteringFailed``;
- planner: rigid probe poses whose z axis points into the skin; deterministic;
- needle_planner: a rigid probe pose, a depth within the guide's limit, the target kept.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from autobiopsy.components import KINDS, Registry, default_registry
from autobiopsy.context import BuildContext
from autobiopsy.devices import Device
from autobiopsy.errors import (
    AutobiopsyError,
    ClusteringFailed,
    DetectionFailed,
    DeviceDisconnected,
    NeedleError,
    PlanningFailed,
)
from autobiopsy.model import ClusterResult, Detection, NeedlePlan, ScanPath, UltrasoundFrame
from autobiopsy.testing import samples
from autobiopsy.tool import ToolModel


class ConformanceError(AssertionError):
    """One or more conformance checks failed; ``failures`` maps check name to message."""

    def __init__(self, failures: dict[str, str]) -> None:
        self.failures = failures
        super().__init__("\n".join(f"{k}: {v}" for k, v in failures.items()))


class _Tripwire:
    """A world that fails any use: constructors must only store their context."""

    def __getattr__(self, name: str) -> Any:
        raise AssertionError(f"constructor used context.world.{name}")


Check = Callable[[], None]


def iter_checks(kind: str, name: str, *, params: dict[str, Any] | None = None,
                registry: Registry | None = None,
                context: BuildContext | None = None) -> Iterator[tuple[str, Check]]:
    """Named checks for component ``(kind, name)``.

    Args:
        params: parameters to build it with (default: the Config's defaults).
        registry: where to find it (default: the process-wide registry).
        context: context for checks that use the component (simulated devices need its
            world); default a context with seed 0 and no world.
    """
    reg = registry if registry is not None else default_registry()
    prm = dict(params or {})
    ctx = context if context is not None else BuildContext(seed=0, slot=kind)

    def build(seed: int = 0) -> Any:
        c = BuildContext(seed=seed, slot=kind, world=ctx.world, safety=ctx.safety)
        return reg.create(kind, name, c, **prm)

    def config_constructs() -> None:
        spec = reg.get(kind, name).spec
        spec.config.model_validate(prm)
        extra = spec.config.model_config.get("extra")
        if extra != "forbid":
            raise AssertionError(f"{spec.config.__name__} should forbid unknown keys "
                                 f"(model_config extra='forbid'), has {extra!r}")

    def factory_returns_kind() -> None:
        obj = build()
        if not isinstance(obj, KINDS[kind].base):
            raise AssertionError(f"factory returned {type(obj).__name__}")

    def constructor_is_inert() -> None:
        tripwire = BuildContext(seed=0, slot=kind, world=_Tripwire(), safety=ctx.safety)
        obj = reg.create(kind, name, tripwire, **prm)
        if isinstance(obj, Device) and obj.connected:
            raise AssertionError("device is connected right after construction")

    yield "config_constructs", config_constructs
    yield "factory_returns_kind", factory_returns_kind
    yield "constructor_is_inert", constructor_is_inert

    section = KINDS[kind].section
    if section == "devices" and (ctx.world is not None or context is not None):
        yield from _device_checks(build)
    extra = {
        "detector": _detector_checks,
        "clusterer": _clusterer_checks,
        "planner": _planner_checks,
        "needle_planner": _needle_checks,
    }.get(kind)
    if extra is not None:
        yield from extra(build)


def _device_checks(build: Callable[..., Any]) -> Iterator[tuple[str, Check]]:
    def lifecycle() -> None:
        dev = build()
        try:
            if dev.connected:
                raise AssertionError("connected before connect()")
            dev.connect()
            dev.connect()
            if not dev.connected:
                raise AssertionError("not connected after connect()")
        finally:
            dev.close()
            dev.close()
        if dev.connected:
            raise AssertionError("still connected after close()")
        with build() as d2:
            if not d2.connected:
                raise AssertionError("context manager did not connect")

    def use_before_connect() -> None:
        dev = build()
        method = {"arm": "state", "camera": "capture", "ultrasound": "frame",
                  "needle_driver": "state"}[dev.kind]
        try:
            getattr(dev, method)()
        except DeviceDisconnected:
            return
        except AutobiopsyError as exc:
            raise AssertionError(f"{method}() before connect raised {type(exc).__name__}, "
                                 "expected DeviceDisconnected") from exc
        raise AssertionError(f"{method}() before connect() did not raise DeviceDisconnected")

    yield "device_lifecycle", lifecycle
    yield "device_use_before_connect", use_before_connect


def _detections_ok(dets: Any, frame: UltrasoundFrame) -> None:
    if not isinstance(dets, list) or not all(isinstance(d, Detection) for d in dets):
        raise AssertionError("detect() must return list[Detection]")
    h, w = frame.image.shape
    for d in dets:
        x, y = d.center_px
        if not (0 <= x < w and 0 <= y < h):
            raise AssertionError(f"centre {d.center_px} outside the {w}x{h} image")
        if len(d.pixels) and (d.pixels.min() < 0 or d.pixels[:, 0].max() >= w
                              or d.pixels[:, 1].max() >= h):
            raise AssertionError("target pixels outside the image")


def _detector_checks(build: Callable[..., Any]) -> Iterator[tuple[str, Check]]:
    def output_types() -> None:
        frame = samples.ultrasound_frame(with_lesion=True)
        _detections_ok(build().detect(frame), frame)

    def deterministic() -> None:
        frame = samples.ultrasound_frame(with_lesion=True, seed=3)
        a, b = build(seed=5).detect(frame), build(seed=5).detect(frame)
        if [d.model_dump_json() for d in a] != [d.model_dump_json() for d in b]:
            raise AssertionError("same seed and frame gave different detections")

    def empty_and_tiny() -> None:
        det = build()
        frame = samples.ultrasound_frame(with_lesion=False)
        _detections_ok(det.detect(frame), frame)
        tiny = UltrasoundFrame(image=np.zeros((4, 4), dtype=np.uint8))
        with contextlib.suppress(DetectionFailed):
            _detections_ok(det.detect(tiny), tiny)

    yield "detector_output_types", output_types
    yield "detector_deterministic", deterministic
    yield "detector_blank_and_tiny_frames", empty_and_tiny


def _clusterer_checks(build: Callable[..., Any]) -> Iterator[tuple[str, Check]]:
    def labels() -> None:
        pts, _ = samples.blob_points()
        lab = np.asarray(build().fit_predict(pts))
        if lab.shape != (len(pts),) or lab.dtype.kind not in "iu":
            raise AssertionError(f"labels must be (N,) integers, got {lab.shape} {lab.dtype}")
        if lab.min() < -1:
            raise AssertionError("labels below -1")

    def lesions_in_metres() -> None:
        pts, centres = samples.blob_points()
        res = build().cluster(pts)
        if not isinstance(res, ClusterResult):
            raise AssertionError("cluster() must return ClusterResult")
        if not res.lesions:
            raise AssertionError("no lesion found in three dense blobs")
        for les in res.lesions:
            d = np.min(np.linalg.norm(centres - les.centroid, axis=1))
            if d > 0.005:
                raise AssertionError(f"lesion at {les.centroid} is {d * 1e3:.1f} mm from any "
                                     "blob centre (units must be metres)")

    def deterministic() -> None:
        pts, _ = samples.blob_points(seed=2)
        a, b = build(seed=1).cluster(pts), build(seed=1).cluster(pts)
        if a.model_dump_json() != b.model_dump_json():
            raise AssertionError("same input gave different clusters")

    def empty() -> None:
        try:
            res = build().cluster(np.zeros((0, 3)))
        except ClusteringFailed:
            return
        if res.lesions:
            raise AssertionError("lesions found in no points")

    yield "clusterer_labels", labels
    yield "clusterer_lesions_in_metres", lesions_in_metres
    yield "clusterer_deterministic", deterministic
    yield "clusterer_empty_input", empty


def _planner_checks(build: Callable[..., Any]) -> Iterator[tuple[str, Check]]:
    def poses_into_skin() -> None:
        patch = samples.skin_patch()
        try:
            path = build().plan(patch)
        except PlanningFailed as exc:
            raise AssertionError(f"plan failed on a plain patch: {exc}") from exc
        if not isinstance(path, ScanPath) or len(path) == 0:
            raise AssertionError("plan() must return a non-empty ScanPath")
        for k in range(len(path)):
            R = path.poses[k][:3, :3]
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
                raise AssertionError(f"pose {k} is not rigid")
            if R[:, 2] @ np.array([0.0, 0.0, -1.0]) < 0.5:
                raise AssertionError(f"pose {k}: probe z axis does not point into the skin")

    def deterministic() -> None:
        patch = samples.skin_patch()
        a, b = build(seed=1).plan(patch), build(seed=1).plan(patch)
        if not np.array_equal(a.poses, b.poses):
            raise AssertionError("same patch gave different plans")

    yield "planner_poses_into_skin", poses_into_skin
    yield "planner_deterministic", deterministic


def _needle_checks(build: Callable[..., Any]) -> Iterator[tuple[str, Check]]:
    def plan_ok() -> None:
        tool = ToolModel()
        les = samples.lesion(depth_m=0.05)
        try:
            plan = build().plan(les, samples.skin_patch(), tool)
        except NeedleError as exc:
            raise AssertionError(f"no plan for a lesion 50 mm deep: {exc}") from exc
        if not isinstance(plan, NeedlePlan):
            raise AssertionError("plan() must return NeedlePlan")
        if plan.depth_m > tool.needle_guide.max_depth_m:
            raise AssertionError("depth beyond the guide's maximum")
        if np.linalg.norm(plan.target - les.centroid) > 1e-6:
            raise AssertionError("plan.target must be the lesion centroid")

    yield "needle_planner_plan", plan_ok


def check_component(kind: str, name: str, **kwargs: Any) -> None:
    """Run every check of :func:`iter_checks`; raise :class:`ConformanceError` on failures."""
    failures: dict[str, str] = {}
    for check_name, check in iter_checks(kind, name, **kwargs):
        try:
            check()
        except Exception as exc:
            failures[check_name] = f"{type(exc).__name__}: {exc}"
    if failures:
        raise ConformanceError(failures)
