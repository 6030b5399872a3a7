"""Every component the autobiopsy distribution ships passes the conformance kit, one test per
check (``<kind>-<name>-<check>``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, nullcontext
from typing import Any

import pytest

from autobiopsy.components import KINDS, Registry
from autobiopsy.context import BuildContext
from autobiopsy.testing import NamedCheck, checks_for, iter_checks, parametrize_with_checks
from tests.dynamixel.emulated import emulated_guide_params
from tests.igtl.emulated import emulated_us_params
from tests.kst.emulated import emulated_kst_params
from tests.realsense.emulated import recorded_camera_params
from tests.replay.recorded import recorded_params

_REG = Registry()
BUILTINS = [(c.spec.kind, c.spec.name) for c in _REG.components()
            if c.distribution == "autobiopsy" and c.spec.kind != "world"]
STAGES = [(k, n) for k, n in BUILTINS if KINDS[k].section != "devices"]
#: Parameters for checks that would otherwise be slow (a full-size simulated capture renders
#: for seconds); the behaviour checked does not depend on them.
PARAMS: dict[tuple[str, str], dict[str, Any]] = {("camera", "pybullet"): {"width": 160,
                                                                          "height": 120}}
DEVICES = [(k, n, f.__name__) for k, n in BUILTINS if KINDS[k].section == "devices"
           for f in checks_for(k)]


@pytest.fixture(scope="module")
def sim_world() -> Iterator[Any]:
    if "pybullet" not in _REG.names("world"):
        pytest.skip("no simulated world installed")
    world = _REG.create("world", "pybullet", BuildContext(seed=0, slot="world"))
    yield world
    world.close()


#: The known-distance check hands the evaluator no ultrasound frames; ``us-needle`` measures
#: the needle in frames, so without any it honestly reports the needle not visible (its
#: distance checks are in tests/evaluation/test_us_needle.py).
EXPECTED_FAILED = {("evaluator", "us-needle"): {
    "check_evaluator_known_distance": "measures the needle in US frames; the check gives none"},
    # plays back a --record run's scan path, whatever the patch (tests/replay test it)
    ("planner", "replay"): {
        "check_planner_poses_into_skin": "returns a recorded path; the check gives no recording",
        "check_planner_deterministic": "returns a recorded path; the check gives no recording"}}


@parametrize_with_checks(STAGES, registry=_REG,
                         expected_failed=lambda k, n: EXPECTED_FAILED.get((k, n), {}))
def test_builtin_stage_conforms(check: NamedCheck) -> None:
    check()


#: Real-hardware adapters are checked against their emulators: (kind, name) → a context
#: manager that starts one and yields the params pointing the adapter at it.
EMULATED: dict[tuple[str, str], Callable[[], AbstractContextManager[dict[str, Any]]]] = {
    ("needle_driver", "dynamixel-ings"): emulated_guide_params,
    ("arm", "kst-iiwa"): emulated_kst_params,
    ("ultrasound", "plus-igtl"): emulated_us_params,
    ("camera", "realsense"): recorded_camera_params,
    **{(kind, "replay"): recorded_params  # a small --record recording
       for kind in ("arm", "camera", "ultrasound", "needle_driver")},
}


@pytest.mark.parametrize("kind, name, check_name", DEVICES,
                         ids=[f"{k}-{n}-{c}" for k, n, c in DEVICES])
def test_builtin_device_conforms(kind: str, name: str, check_name: str, sim_world: Any) -> None:
    emulated = EMULATED.get((kind, name), lambda: nullcontext(PARAMS.get((kind, name)) or {}))
    with emulated() as params:
        (check,) = iter_checks(kind, name, registry=_REG, select=[check_name], params=params,
                               context=BuildContext(seed=0, slot=kind, world=sim_world))
        check()


def test_there_are_builtins() -> None:
    kinds = {k for k, _ in BUILTINS}
    assert {"detector", "clusterer", "controller", "keypoints", "registration",
            "evaluator", "arm"} <= kinds
