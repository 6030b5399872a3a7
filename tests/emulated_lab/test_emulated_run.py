"""The whole procedure on the emulated lab (issue 10, done-when): `profiles/emulated-lab.yaml`
with the four real adapters — KST, Dynamixel, PLUS/OpenIGTLink, RealSense from a `.db3` — on
their emulators, backed by the one simulated world, served live to a plain pyigtl client as
`--slicer` serves it; and the same short run on the simulated twin (`arm: pybullet-kst`,
`camera: pybullet-d435i`, `needle_driver: pybullet-xm`, `ultrasound: pybullet-plus`: same
seed, world parameters, controller law and periods, the camera's z16 depth, the guide's
counts and polls, the probe's per-instant noise, no wire). The targets must be hit, the
emulated errors within the issue's 0.5 mm of the twin's (TWIN_TOLERANCE_M), and the client
must have received IMAGE, TRANSFORM and POINT messages matching the run's frames and lesions.

The scan is shortened as in `tests/test_end_to_end.py` (3 sweeps, two targets, nothing saved).
Each run is one module-scoped fixture, shared by the checks here.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyigtl
import pytest
import yaml

import autobiopsy
from autobiopsy.components import Registry
from autobiopsy.hardware.igtl.geometry import image_to_probe_mm
from autobiopsy.hardware.igtl.live_view import open_live_view
from tests import fakes

ROOT = Path(__file__).resolve().parents[2]
LESIONS = 2
DIAMETER_RANGE_M = (0.015, 0.020)
SHORT = {
    "stages": {"planner": {"plugin": "multi-sweep", "params": {"sweeps": 3}}},
    "workflow": {"save_frames": "none", "volume_voxel_mm": 0},
}
PHANTOM = {"center_xy_m": [0.66, 0.0], "lesion_count": LESIONS,
           "lesion_diameter_range_m": list(DIAMETER_RANGE_M)}
#: How far the emulated run's targeting errors may be from the twin's, m: the issue's 0.5 mm.
#: Measured 0.000 mm (docs/hardware.md, "The emulated lab"): with the guide's twin
#: (`pybullet-xm`: whole counts, the adapter's polls on bus time) and the probe's
#: (`pybullet-plus`: the PLUS emulator's per-instant noise) the two worlds run in lockstep
#: (test_the_twin_runs_in_lockstep_with_the_emulated_lab).
TWIN_TOLERANCE_M = 0.5e-3


def _profile(tmp: Path, name: str, overrides: dict) -> Path:
    data = {"extends": str(ROOT / "profiles" / "emulated-lab.yaml"), "name": name,
            **SHORT, **overrides}
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


class Listener:
    """A plain pyigtl client that keeps every message it is handed, by device."""

    def __init__(self, port: int) -> None:
        self.client = pyigtl.OpenIGTLinkClient("127.0.0.1", port)
        self.messages: dict[str, list[Any]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.wait(0.02):
            self._take()

    def _take(self) -> None:
        for m in self.client.get_latest_messages():
            self.messages.setdefault(m.device_name, []).append(m)

    def wait_for_step(self, step: str, timeout_s: float = 10.0) -> None:
        """Until the STRING ``Step`` says ``step`` (or ``timeout_s`` passed)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            steps = self.messages.get("Step", [])
            if steps and steps[-1].string == step:
                return
            time.sleep(0.05)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._take()
        self.client.stop()


@pytest.fixture(scope="module")
def emulated(tmp_path_factory):
    """The short emulated run, with the live view on a free port and a pyigtl client on it:
    (report, frames and lesions the observers saw, messages the client received)."""
    tmp = tmp_path_factory.mktemp("emulated")
    view, seen = open_live_view("127.0.0.1:0"), fakes.Seen()
    registry = Registry(plugins=[view, seen])
    listener = Listener(view.server.port)
    try:
        report = autobiopsy.run(_profile(tmp, "emulated",
                                         {"world": {"params": {"phantom": PHANTOM}}}),
                                out_dir=tmp / "emulated", registry=registry)
        listener.wait_for_step("finished")  # the server's last messages reach the client
    finally:
        listener.stop()
        view.close()
    return report, seen, listener.messages


@pytest.fixture(scope="module")
def twin_run(tmp_path_factory):
    """The same short run simulated like for like on `world: pybullet` (`arm: pybullet-kst`,
    `camera: pybullet-d435i`, `needle_driver: pybullet-xm`, `ultrasound: pybullet-plus`):
    (report, frames the observer saw)."""
    tmp = tmp_path_factory.mktemp("twin")
    seen = fakes.Seen()
    path = _profile(tmp, "twin", {
        "world": {"plugin": "pybullet", "params": {"errors": "default", "phantom": PHANTOM}},
        "devices": {"arm": {"plugin": "pybullet-kst"}, "needle_driver": {"plugin": "pybullet-xm"},
                    "ultrasound": {"plugin": "pybullet-plus"},
                    "camera": {"plugin": "pybullet-d435i"}},
    })
    return autobiopsy.run(path, out_dir=tmp / "twin", registry=Registry(plugins=[seen])), seen


def _truth(report) -> dict[int, float]:
    return {r.lesion_label: r.error_m for r in report.results if r.evaluator == "ground-truth"}


def _by_target(report) -> list[tuple[np.ndarray, float]]:
    """(true target centre, error) of each ground-truth result (cluster labels are not
    comparable between runs: their order depends on the false lesions each run saw)."""
    return [(np.asarray(r.target_true, dtype=float), float(r.error_m)) for r in report.results
            if r.evaluator == "ground-truth" and r.error_m is not None]


def _mm(T: np.ndarray) -> np.ndarray:
    out = np.array(T, dtype=float)
    out[:3, 3] *= 1000.0
    return out


@pytest.mark.slow
def test_the_emulated_lab_completes_the_procedure_on_the_four_real_adapters(emulated):
    report, seen, _ = emulated
    assert report.status == "completed", (report.failed_step, report.error_type, report.error)
    for slot, plugin in (("arm", "kst-iiwa"), ("needle_driver", "dynamixel-ings"),
                         ("ultrasound", "plus-igtl"), ("camera", "realsense")):
        assert report.components[slot].startswith(plugin), report.components
    # the frames came over the wire (the reader's host clock stamped each one); neither PLUS
    # nor the KST server reports skin contact: the engine infers it from the KST's force
    # along the probe axis (the scan's frames are all taken pressing on the skin)
    assert report.frames > 0 and len(seen.frames) == report.frames
    assert all(f.host_time_s is not None and f.in_contact is not None for f in seen.frames)
    assert report.frames_in_contact == sum(bool(f.in_contact) for f in seen.frames)
    assert report.frames_in_contact >= 0.9 * report.frames
    assert report.contact.force_mean_n > 1.0
    errors = _truth(report)
    assert len(errors) == LESIONS, errors
    for label, err in errors.items():
        assert err is not None and err < DIAMETER_RANGE_M[0] / 2, (label, err)
    assert all(r.hit for r in report.results if r.evaluator == "ground-truth")


@pytest.mark.slow
def test_the_emulated_errors_are_close_to_the_twins(emulated, twin_run):
    report, twin_run = emulated[0], twin_run[0]
    assert twin_run.status == "completed", (twin_run.failed_step, twin_run.error)
    # Every target both runs needled (a run may skip one whose confirmation image at the
    # reached pose shows no detection within the tolerance: a borderline, per-run outcome).
    emu, twin = _by_target(report), _by_target(twin_run)
    diffs = []
    for target, err in emu:
        near = [tw for tw in twin if np.linalg.norm(tw[0] - target) < DIAMETER_RANGE_M[0] / 2]
        if near:
            diffs.append(abs(err - near[0][1]))
    assert diffs, "no target needled in both runs"
    assert max(diffs) < TWIN_TOLERANCE_M, [round(d * 1e3, 3) for d in diffs]


@pytest.mark.slow
def test_the_twin_runs_in_lockstep_with_the_emulated_lab(emulated, twin_run):
    # the same frames at the same instants of the world: the guide's bus time and the KST
    # periods pass alike, the probe's noise is drawn per instant in both, numbers
    # round-trip the wires exactly
    (report, seen, _), (twin_report, twin_seen) = emulated, twin_run
    assert len(seen.frames) == len(twin_seen.frames) == report.frames
    for a, b in zip(seen.frames, twin_seen.frames, strict=True):
        assert abs(a.timestamp - b.timestamp) < 1e-6, (a.index, a.timestamp, b.timestamp)
        np.testing.assert_allclose(np.asarray(a.probe_pose.matrix),
                                   np.asarray(b.probe_pose.matrix), atol=1e-9)
        assert np.array_equal(a.image, b.image), a.index
    errors = [(r.evaluator, r.error_m) for r in report.results]
    twin_errors = [(r.evaluator, r.error_m) for r in twin_report.results]
    assert [e[0] for e in errors] == [e[0] for e in twin_errors]
    for (name, a_m), (_, b_m) in zip(errors, twin_errors, strict=True):
        assert (a_m is None) == (b_m is None), name
        if a_m is not None:
            assert abs(a_m - b_m) < 1e-9, (name, a_m, b_m)  # the same to rounding


@pytest.mark.slow
def test_a_pyigtl_client_on_the_live_view_receives_the_runs_frames_and_lesions(emulated):
    report, seen, got = emulated
    assert {"USFrame", "ProbeToBase", "Lesions"} <= set(got), sorted(got)
    # every IMAGE is one of the run's frames, placed at its T_B^F (mm)
    by_image = {f.image.tobytes(): f for f in seen.frames}
    for msg in got["USFrame"]:
        frame = by_image.get(np.asarray(msg.image)[0].tobytes())
        assert frame is not None, "an IMAGE that is none of the run's frames"
        T_B_U = _mm(np.asarray(frame.probe_pose.matrix))
        np.testing.assert_allclose(msg.ijk_to_world_matrix,
                                   T_B_U @ image_to_probe_mm(frame.spacing_mm, frame.origin_px),
                                   atol=1e-3)
    # every ProbeToBase is the pose of one of the run's frames
    poses = np.array([_mm(np.asarray(f.probe_pose.matrix)) for f in seen.frames])
    for msg in got["ProbeToBase"]:
        assert np.abs(poses - np.asarray(msg.matrix)).max(axis=(1, 2)).min() < 1e-3
    # the last POINT message holds every lesion the run found, at its centroid (mm)
    assert seen.lesions and len(seen.lesions) >= LESIONS
    last = got["Lesions"][-1]
    np.testing.assert_allclose(np.asarray(last.positions, dtype=float),
                               np.array([les.centroid for les in seen.lesions]) * 1000.0,
                               atol=1e-3)
    assert last.names == [f"lesion {les.label}" for les in seen.lesions]
    assert report.status == "completed"
