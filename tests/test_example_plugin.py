"""The third-party example package in docs/examples is found, conforms, and runs from a
profile."""

from __future__ import annotations

import importlib.metadata as md

from autobiopsy.components import Registry
from autobiopsy.engine import Engine
from autobiopsy.profiles import load_profile
from autobiopsy.testing import check_component
from tests import fakes


def test_found_through_its_entry_point():
    eps = [ep for ep in md.entry_points(group="autobiopsy.plugins") if ep.name == "blobs"]
    assert eps and eps[0].dist is not None
    assert eps[0].dist.name == "autobiopsy-example-plugin"
    comp = Registry().get("detector", "blobs")
    assert comp.distribution == "autobiopsy-example-plugin" and comp.version == "0.1.0"


def test_passes_the_conformance_kit():
    check_component("detector", "blobs")


def test_selected_by_a_profile_and_used_in_a_run(registry, write_profile, tmp_path):
    data = fakes.full_profile_data()
    data["stages"]["detector"] = {"plugin": "blobs", "params": {"percentile": 98.0}}
    profile = load_profile(write_profile(data), registry)
    assert profile.stages.detector is not None
    report = Engine(profile, out_dir=tmp_path / "run", registry=registry).run()
    assert report.components["detector"].startswith("blobs (autobiopsy-example-plugin 0.1.0)")
    assert report.status == "completed", report.error
    assert report.detections >= 1
