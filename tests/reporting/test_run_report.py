"""report.html of a run: written at the end of every run, self-contained (every image
decodes, no outside reference), readable in a headless browser, drawn again by
``autobiopsy report``, and never failing for missing or damaged data."""

from __future__ import annotations

import json
import logging
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner, Result

from autobiopsy import components
from autobiopsy.cli import main
from autobiopsy.components import Registry
from autobiopsy.reporting import run_data, scan_page
from autobiopsy.reporting.run_report import build_run_report, pick_frames
from tests import fakes
from tests.reporting.browser import assert_page_loads

SECTIONS = ["Outcome", "Steps", "Point cloud, atlas and ROI", "Scan path", "Force and contact",
            "Ultrasound frames", "Lesion clusters", "Needles"]


@pytest.fixture(scope="module")
def fake_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Result]]:
    """One run of the fakes through ``autobiopsy run`` (the built-in report observer loaded
    from its entry point), shared by the tests of this module."""
    root = tmp_path_factory.mktemp("report")
    saved = components._default
    components._default = Registry(plugins=[fakes])
    fakes.JOURNAL.clear()
    try:
        profile = root / "fake.yaml"
        data = fakes.full_profile_data()
        data["workflow"]["save_frames"] = "all"
        profile.write_text(yaml.safe_dump(data))
        res = CliRunner().invoke(main, ["run", str(profile), "--out", str(root / "run")])
        yield root / "run", res
    finally:
        components._default = saved


def _sections(path: Path) -> list[str]:
    return re.findall(r'<section id="s\d+"><h2>(.*?)</h2>', path.read_text())


def test_the_run_command_writes_a_self_contained_page(fake_run: tuple[Path, Result]) -> None:
    run_dir, res = fake_run
    assert res.exit_code == 0, res.output
    # not a terminal: no live progress, no control characters, the final table as before
    assert "\x1b" not in res.output and "\r" not in res.output and "elapsed" not in res.output
    assert "fake: completed" in res.output and "run folder:" in res.output
    page = run_dir / "report.html"
    assert f"\nrun page: {page} (open it in a browser)\n" in res.output
    scan = scan_page(page)
    assert scan.problems == []
    assert len(scan.images) == 6 and all(w > 100 and h > 100 for w, h in scan.images)
    assert _sections(page) == SECTIONS
    assert page.stat().st_size < 3e6
    assert "not drawn" not in page.read_text()
    with np.load(run_dir / run_data.DATA_FILE) as npz:
        assert {"cloud", "atlas_skin", "atlas_organ", "roi", "path", "motion_force_n"} <= \
            set(npz.files)
        assert len(npz["motion_force_n"]) == len(npz["path"])  # the scan's motions only


def test_the_page_opens_in_a_headless_browser(fake_run: tuple[Path, Result]) -> None:
    seen = assert_page_loads(fake_run[0] / "report.html", min_images=6)
    assert seen.title == "fake: completed"


def test_report_command_draws_the_page_again(fake_run: tuple[Path, Result],
                                             tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(fake_run[0], copy, ignore=shutil.ignore_patterns(".lock", "report.html"))
    res = CliRunner().invoke(main, ["report", str(copy)])
    assert res.exit_code == 0, res.output
    assert res.output.startswith(f"wrote {copy / 'report.html'} (")
    assert _sections(copy / "report.html") == SECTIONS
    assert len(scan_page(copy / "report.html").images) == 6


def test_report_command_refuses_a_folder_without_a_run(tmp_path: Path) -> None:
    res = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert res.exit_code == 2
    assert res.output.strip() == f"error: {tmp_path}: no report.json here (not a run folder)"
    res = CliRunner().invoke(main, ["report", str(tmp_path / "nope")])
    assert (res.exit_code, res.output.strip()) == (2, f"error: {tmp_path / 'nope'}: no such "
                                                       "folder")


def test_missing_and_damaged_data_become_notes(fake_run: tuple[Path, Result], tmp_path: Path,
                                               caplog: pytest.LogCaptureFixture) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(fake_run[0], copy, ignore=shutil.ignore_patterns(".lock"))
    with np.load(copy / run_data.DATA_FILE) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["path"] = arrays["path"][:, :2]  # a scan path that cannot be drawn
    del arrays["cloud"], arrays["motion_end_s"]
    np.savez(copy / run_data.DATA_FILE, **arrays)  # type: ignore[arg-type]
    rep = json.loads((copy / "report.json").read_text())
    rep["insertions"] = [{"plan": "garbage"}]
    (copy / "report.json").write_text(json.dumps(rep))
    (copy / "scan.jsonl").write_text('{"index": 0, "png": "frames/missing.png"}\n{cut')
    with caplog.at_level(logging.WARNING):
        text = build_run_report(copy).render()
    notes = re.findall(r'<p class="note">(.*?)</p>', text)
    assert any(n.startswith("Planned probe positions per sweep (in order) and those reached "
                            "at the frames: not drawn (IndexError") for n in notes), notes
    assert "No scan motions in this run folder." in notes
    assert any(n.startswith("Sample frames; detections circled") and "does not decode" in n
               for n in notes), notes
    assert any(n.startswith("section needles not written (") for n in notes), notes
    assert "Not in this run: camera cloud." in text
    assert len(caplog.records) >= 3


def test_run_data_skips_what_it_cannot_read(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="autobiopsy.reporting.run_data"):
        out = run_data.collect({"capture": object(), "patch": None})
    assert out == {}
    assert caplog.records[0].getMessage().startswith("report data cloud not kept: "
                                                     "AttributeError")


def test_sample_frames_prefer_detections_spread_over_the_scan() -> None:
    rows = [{"index": i, "png": f"f{i}.png", "detections": [{}] if i % 2 else []}
            for i in range(40)]
    picked = pick_frames(rows, limit=4)
    assert [r["index"] for r in picked] == [1, 13, 27, 39]
    few = [{"index": 0, "png": "a"}, {"index": 5, "png": "b", "detections": [{}]},
           {"index": 7}]
    assert [r["index"] for r in pick_frames(few, limit=4)] == [0, 5]


def test_the_observer_never_raises(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    from autobiopsy.reporting import plugin

    with caplog.at_level(logging.WARNING, logger="autobiopsy.reporting"):
        plugin.autobiopsy_run_finished(report=None, run_dir=str(tmp_path / "gone"),
                                       extra={"data": {"capture": object()}})
    messages = [r.getMessage() for r in caplog.records]
    assert messages[0].startswith("report data cloud not kept: AttributeError"), messages
    assert messages[-2].startswith("report_data.npz not written: "), messages
    assert messages[-1].startswith("report.html not written: ConfigError"), messages
