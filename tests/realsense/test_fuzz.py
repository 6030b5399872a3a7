"""The adapter's own parsing, fuzzed in bounded time (a fixed number of examples, no
deadline): the ``source`` string and the ``.db3`` frame counter on arbitrary bytes. (The
frames themselves are decoded by the SDK: damaged ones are in test_faults.py.)"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from autobiopsy.hardware.realsense.camera import RealSenseConfig, recorded_frame_counts
from tests.realsense import scenes

BOUNDED = settings(max_examples=int(os.environ.get("AUTOBIOPSY_FUZZ_EXAMPLES", "150")),
                   deadline=None, database=None,
                   suppress_health_check=[HealthCheck.function_scoped_fixture])


@BOUNDED
@given(st.one_of(st.text(max_size=40),
                 st.builds(lambda k, r: f"{k}:{r}", st.sampled_from(["file", "serial", "usb"]),
                           st.text(max_size=30))))
def test_any_source_string_is_one_of_three_forms_or_refused(source):
    try:
        cfg = RealSenseConfig(source=source)
    except ValidationError:
        return
    forms = (cfg.source == "live", cfg.source == "world",  # world: filled in by the rig
             cfg.serial is not None, cfg.recording is not None)
    assert sum(forms) == 1
    if cfg.recording is not None:
        assert cfg.recording.suffix in (".db3", ".bag")


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A small valid recording (its path: hypothesis prints the arguments of a failing
    example, and 79 kB of bytes make that repr a warning, hence an error here)."""
    return scenes.plane_recording(tmp_path_factory.mktemp("fuzz") / "p.db3", 0.5, frames=2,
                                  K=scenes.K_SMALL, shape=scenes.SMALL)


@BOUNDED
@example(kind="flip", cut=0, flips=[3947], junk=b"")  # a flipped byte in a table name: not UTF-8
@given(kind=st.sampled_from(["cut", "flip", "junk"]), cut=st.integers(0, 2**20),
       flips=st.lists(st.integers(0, 2**20), min_size=1, max_size=8),
       junk=st.binary(max_size=4096))
def test_the_frame_counter_never_raises_on_damaged_files(good, tmp_path, kind, cut, flips,
                                                         junk):
    # Positions are taken modulo the file's length (which varies by a few bytes between
    # recordings: host timestamps), so an example means the same damage every time.
    good = good.read_bytes()
    if kind == "cut":
        blob = good[: cut % (len(good) + 1)]
    elif kind == "flip":
        b = bytearray(good)
        for i in flips:
            b[i % len(good)] ^= 0xFF
        blob = bytes(b)
    else:
        blob = junk
    path = tmp_path / "x.db3"
    path.write_bytes(blob)
    counts = recorded_frame_counts(path)
    assert counts is None or (set(counts) == {"depth", "color"}
                              and all(v >= 0 for v in counts.values()))


def test_the_frame_counter_counts_each_stream(tmp_path):
    path = scenes.plane_recording(tmp_path / "p.db3", 0.5, frames=5, depth_frames=2,
                                  K=scenes.K_SMALL, shape=scenes.SMALL)
    assert recorded_frame_counts(path) == {"depth": 2, "color": 5}
    assert recorded_frame_counts(Path(tmp_path / "missing.db3")) is None
    with sqlite3.connect(tmp_path / "empty.db3") as db:
        db.execute("CREATE TABLE t (x)")
    assert recorded_frame_counts(tmp_path / "empty.db3") is None
