"""The live view for 3D Slicer: a plain pyigtl client connected during a run with the fakes
receives what the run did; a client that never reads costs the engine nothing and holds no
growing memory (issue 10 item 4)."""

from __future__ import annotations

import socket
import threading
import time
import tracemalloc

import numpy as np
import pyigtl
import pytest

from autobiopsy import hookimpl
from autobiopsy.components import Registry
from autobiopsy.engine import Engine
from autobiopsy.errors import ConfigError
from autobiopsy.hardware.igtl.geometry import image_to_probe_mm
from autobiopsy.hardware.igtl.live_view import (
    LatestMessageServer,
    LiveView,
    open_live_view,
    parse_address,
)
from autobiopsy.model import Pose, UltrasoundFrame
from autobiopsy.profiles import load_profile
from tests import fakes


def wait_for(client: pyigtl.OpenIGTLinkClient, devices: set[str], last_step: str,
             timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    got: dict = {}
    while True:  # get_latest_messages() hands each message over once: keep the newest
        got.update({m.device_name: m for m in client.get_latest_messages()})
        if devices <= set(got) and got["Step"].string == last_step:
            return got
        assert time.monotonic() < deadline, f"only {sorted(got)} arrived"
        time.sleep(0.02)


def test_parse_address():
    assert parse_address("18944") == ("127.0.0.1", 18944)
    assert parse_address("0.0.0.0:5000") == ("0.0.0.0", 5000)
    assert parse_address("0") == ("127.0.0.1", 0)
    for bad in ("x", ":5", "host:70000", "host:", "-1"):
        with pytest.raises(ValueError):
            parse_address(bad)
    with pytest.raises(ConfigError, match="--slicer: port must be"):
        open_live_view("localhost:abc")


def test_binds_loopback_by_default():
    view = open_live_view("0")
    try:
        assert view.server.host == "127.0.0.1"
        assert view.server._listener.getsockname()[0] == "127.0.0.1"
    finally:
        view.close()


def test_pyigtl_client_during_a_run_receives_frames_lesions_and_step(write_profile, tmp_path):
    server = LatestMessageServer(port=0).start()
    view, seen = LiveView(server), fakes.Seen()
    registry = Registry(plugins=[fakes, view, seen])
    client = pyigtl.OpenIGTLinkClient("127.0.0.1", server.port)
    try:
        deadline = time.monotonic() + 10.0
        while server.client_count == 0:
            assert time.monotonic() < deadline, "the client never connected"
            time.sleep(0.01)
        profile = load_profile(write_profile(fakes.full_profile_data()), registry)
        report = Engine(profile, out_dir=tmp_path / "run", registry=registry).run()
        assert report.status == "completed", report.error
        got = wait_for(client, {"USFrame", "ProbeToBase", "Lesions", "NeedleToBase", "Step"},
                       last_step="finished")
    finally:
        client.stop()
        view.close()
    last = seen.frames[-1]
    T_B_U = np.asarray(last.probe_pose.matrix).copy()
    T_B_U[:3, 3] *= 1000.0
    np.testing.assert_array_equal(got["USFrame"].image[0], last.image)
    np.testing.assert_allclose(got["USFrame"].ijk_to_world_matrix,
                               T_B_U @ image_to_probe_mm(last.spacing_mm, last.origin_px),
                               atol=1e-3)
    np.testing.assert_allclose(got["ProbeToBase"].matrix, T_B_U, atol=1e-3)
    expected = np.array([les.centroid for les in seen.lesions]) * 1000.0
    np.testing.assert_allclose(np.array(got["Lesions"].positions), expected, atol=1e-3)
    assert got["Lesions"].names == [f"lesion {les.label}" for les in seen.lesions]
    assert got["Step"].string == "finished"
    needle = np.asarray(got["NeedleToBase"].matrix)
    np.testing.assert_allclose(needle[:3, :3].T @ needle[:3, :3], np.eye(3), atol=1e-5)


def _frame(k: int, image: np.ndarray) -> UltrasoundFrame:
    pose = Pose.from_rt(np.eye(3), [0.5 + 0.002 * k, 0.0, 0.2], child="U")
    return UltrasoundFrame(image=image, probe_pose=pose, index=k)


def test_a_client_that_never_reads_costs_the_engine_nothing_and_holds_no_memory():
    server = LatestMessageServer(port=0, client_buffer_bytes=4096).start()
    view = LiveView(server)
    encoded_on: set[int] = set()
    image_msg = view._image

    def spy(frame, T):
        encoded_on.add(threading.get_ident())
        return image_msg(frame, T)

    view._image = spy  # type: ignore[method-assign]
    stuck = socket.socket()
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stuck.connect(("127.0.0.1", server.port))
    image = np.random.default_rng(0).integers(0, 256, (512, 512), dtype=np.uint8)
    try:
        deadline = time.monotonic() + 10.0
        while server.client_count == 0:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        for k in range(20):  # warm up: the stuck client's buffers fill
            view.autobiopsy_frame_acquired(_frame(k, image))
        time.sleep(0.2)
        tracemalloc.start()
        base = tracemalloc.get_traced_memory()[0]
        for k in range(20, 220):  # 200 frames of 256 kB: 51 MB if anything queued them
            view.autobiopsy_frame_acquired(_frame(k, image))
        grown = tracemalloc.get_traced_memory()[0] - base
        tracemalloc.stop()
        assert grown < 4 * image.nbytes, f"memory grew by {grown} bytes"
        # A second client that reads still gets the newest frame: the stuck one starves no one.
        reader = pyigtl.OpenIGTLinkClient("127.0.0.1", server.port)
        try:
            msg = reader.wait_for_message("USFrame", timeout=10)
            assert msg is not None and msg.ijk_to_world_matrix[0, 3] == pytest.approx(
                (0.5 + 0.002 * 219) * 1000.0 - 256 * 0.2, abs=1e-2)
        finally:
            reader.stop()
    finally:
        stuck.close()
        view.close()
    assert encoded_on and threading.get_ident() not in encoded_on  # never on the engine thread


class Watcher:
    """Connects a pyigtl client to the live view as soon as the run starts (from a hook, so
    the test needs no fixed port)."""

    def __init__(self) -> None:
        self.client: pyigtl.OpenIGTLinkClient | None = None
        self.port: int | None = None

    @hookimpl
    def autobiopsy_step_started(self, step):
        if self.client is None:
            from autobiopsy.components import default_registry

            view = default_registry().pm.get_plugin("slicer-live-view")
            self.port = view.server.port
            self.client = pyigtl.OpenIGTLinkClient("127.0.0.1", self.port)
            deadline = time.monotonic() + 10.0
            while view.server.client_count == 0:
                assert time.monotonic() < deadline
                time.sleep(0.01)


def test_cli_run_with_slicer_serves_the_run_then_closes(registry, write_profile, tmp_path):
    from click.testing import CliRunner

    from autobiopsy.cli import main

    watcher = Watcher()
    registry.pm.register(watcher, name="watcher")
    path = write_profile(fakes.full_profile_data())
    res = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "r"),
                                    "--slicer", "0"])
    try:
        assert res.exit_code == 0, res.output
        assert "live view for 3D Slicer (OpenIGTLink) on 127.0.0.1:" in res.output
        assert watcher.client is not None
        msg = watcher.client.wait_for_message("Lesions", timeout=10)
        assert msg is not None and len(msg.positions) == 1
    finally:
        if watcher.client is not None:
            watcher.client.stop()
    assert registry.pm.get_plugin("slicer-live-view") is None  # unregistered after the run
    with pytest.raises(OSError), socket.create_connection(("127.0.0.1", watcher.port), 1):
        pass  # and no longer listening


def test_cli_bad_slicer_address_is_an_input_error(registry, write_profile, tmp_path):
    from click.testing import CliRunner

    from autobiopsy.cli import main

    path = write_profile(fakes.full_profile_data())
    res = CliRunner().invoke(main, ["run", str(path), "--out", str(tmp_path / "r"),
                                    "--slicer", "localhost:99999"])
    assert res.exit_code == 2
    assert "--slicer: port must be in 0..65535" in res.output and "Traceback" not in res.output


def test_scan_path_is_a_polyline_of_the_probe_positions():
    from autobiopsy.hardware.igtl.protocol import MessageReader

    server = LatestMessageServer(port=0).start()
    view = LiveView(server)
    image = np.zeros((8, 8), np.uint8)
    for k in (0, 1, 1, 2):  # the repeated pose (< 1 mm away) adds no point
        view.autobiopsy_frame_acquired(_frame(k, image))
    try:
        with socket.create_connection(("127.0.0.1", server.port), 5) as sock:
            reader = MessageReader(sock)
            bodies = {}
            while "ScanPath" not in bodies:
                header, body = reader.read_raw(timeout_s=5.0)
                bodies[header.device] = body
    finally:
        view.close()
    body = bodies["ScanPath"]
    counts = np.frombuffer(body[:40], ">u4")
    n_points, n_lines, lines_bytes = int(counts[0]), int(counts[3]), int(counts[4])
    assert (n_points, counts[1], n_lines, counts[5], counts[7], counts[9]) == (3, 0, 1, 0, 0, 0)
    points = np.frombuffer(body[40:40 + 12 * n_points], ">f4").reshape(-1, 3)
    lines = np.frombuffer(body[40 + 12 * n_points:40 + 12 * n_points + lines_bytes], ">u4")
    np.testing.assert_allclose(points[:, 0], [500.0, 502.0, 504.0], atol=1e-3)
    np.testing.assert_allclose(points[:, 2], 200.0, atol=1e-3)
    assert lines.tolist() == [3, 0, 1, 2]
