"""The conformance kit catches what it claims to catch."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import BaseModel

from autobiopsy import hookimpl
from autobiopsy.components import ComponentSpec, Registry
from autobiopsy.model import Detection, UltrasoundFrame
from autobiopsy.stages import LesionDetector
from autobiopsy.testing import ConformanceError, check_component
from tests import fakes


class LooseConfig(BaseModel):
    pass


class GreedyDetector(LesionDetector):
    """Touches the world in its constructor and returns pixels outside the image."""

    def __init__(self, config, context):
        super().__init__(config, context)
        if context.world is not None:
            _ = context.world.phantom

    def detect(self, frame: UltrasoundFrame) -> list[Detection]:
        return [Detection(center_px=np.array([900.0, 10.0]), radius_px=5, score=0.5,
                          pixels=np.zeros((0, 2), np.int32))]


class Bad:
    @hookimpl
    def autobiopsy_components(self):
        return [ComponentSpec(kind="detector", name="greedy", config=LooseConfig,
                              factory=GreedyDetector)]


def test_kit_reports_every_failure():
    reg = Registry(plugins=[Bad()], autoload=False)
    with pytest.raises(ConformanceError) as exc:
        check_component("detector", "greedy", registry=reg)
    failures = exc.value.failures
    assert "config_constructs" in failures and "extra='forbid'" in failures["config_constructs"]
    assert "constructor_is_inert" in failures
    assert "detector_output_types" in failures and "outside" in failures["detector_output_types"]


@pytest.mark.parametrize("kind", ["detector", "clusterer", "planner", "needle_planner",
                                  "keypoints", "registration", "controller", "evaluator"])
def test_fakes_pass_the_common_checks(kind):
    reg = Registry(plugins=[fakes], autoload=False)
    check_component(kind, "fake", registry=reg)
