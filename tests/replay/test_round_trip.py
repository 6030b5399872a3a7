"""Done-when of issue 10, item 5: a ``--record``ed simulated run replayed offline gives
bit-identical lesions (labels, centroids, extents, point counts, confidences, supports).

A short scan (2 sweeps, the workflow stopped after clustering, no frames or volume saved)
keeps the two runs to about 30 s of CPU.
"""

from __future__ import annotations

import json
from pathlib import Path

import nrrd
import numpy as np
import pytest

from autobiopsy.components import default_registry
from autobiopsy.engine import Engine
from autobiopsy.hardware.recording.recorder import StreamRecorder
from autobiopsy.profiles import load_profile

ROOT = Path(__file__).resolve().parents[2]
WORKFLOW = ["workflow.stop_after=clustering", "workflow.save_frames=none",
            "workflow.volume_voxel_mm=0"]
SHORT = ["stages.planner.params.sweeps=2", *WORKFLOW]


@pytest.mark.slow
def test_a_recorded_run_replays_to_bit_identical_lesions(tmp_path):
    registry = default_registry()
    recorder = StreamRecorder()
    registry.pm.register(recorder, name="stream-recorder")
    try:
        original = Engine(load_profile(ROOT / "profiles" / "sim-position.yaml", registry,
                                       overrides=SHORT),
                          out_dir=tmp_path / "run", registry=registry).run()
    finally:
        registry.pm.unregister(recorder)
    assert original.status == "partial", (original.failed_step, original.error)
    assert original.lesions, "the short scan found nothing to compare"

    # The files open with the tools a lab reads them with.
    folder = tmp_path / "run" / "recording"
    header = nrrd.read_header(str(folder / "ultrasound.seq.nrrd"))
    assert header["sizes"][0] == original.frames and header["kinds"][0] == "list"

    replay = Engine(load_profile(ROOT / "profiles" / "replay.yaml", registry,
                                 overrides=[*WORKFLOW, "workflow.stop_after=needles",
                                            f"devices.ultrasound.params.path="
                                            f"{tmp_path / 'run'}"]),
                    out_dir=tmp_path / "replay", registry=registry).run()
    assert replay.status == "partial", (replay.failed_step, replay.error)
    # the replay planner plays the recorded scan path: the same waypoints, frames and sweeps
    assert replay.frames == original.frames
    assert len(replay.lesions) == len(original.lesions)
    for a, b in zip(original.lesions, replay.lesions, strict=True):
        assert a.label == b.label
        assert np.array_equal(a.centroid, b.centroid)  # bit for bit, not approximately
        assert np.array_equal(a.extent, b.extent)  # the lesion's size (its "radius")
        assert (a.point_count, a.confidence) == (b.point_count, b.confidence)
        assert (a.support_frames, a.support_sweeps) == (b.support_frames, b.support_sweeps)
    # the needles step plans again offline but never inserts: the arm follows the recording
    assert replay.insertions == []
    assert all(r.status == "skipped" for r in replay.steps if r.step.startswith("needle["))
    saved = [json.loads((tmp_path / d / "report.json").read_text())["lesions"]
             for d in ("run", "replay")]
    assert saved[0] == saved[1]
