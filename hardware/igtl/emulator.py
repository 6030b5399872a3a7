"""``IgtlImageServer``: a PLUS-like OpenIGTLink server that streams IMAGE frames, with faults.

Frames come from a callable returning (H, W) uint8 images — the simulated probe of a
``SimWorld`` (:meth:`IgtlImageServer.from_world`) or a folder of PNGs
(:meth:`IgtlImageServer.from_pngs`) — and are sent at ``rate_hz`` to every connected client
as PLUS sends them: device ``Image_Reference``, IJK-to-RAS = image to probe ``T_U^F`` in mm
(:func:`~autobiopsy.hardware.igtl.geometry.image_to_probe_mm`), header timestamp = the
emulator's clock.

Faults (:meth:`IgtlImageServer.inject`), each applied to the next ``count`` frames:

- ``bad_crc``: the header's CRC-64 is wrong;
- ``split_header``: the header goes out in two writes 50 ms apart (legal: the client must
  reassemble it);
- ``stall``: nothing is sent for ``stall_s`` seconds (the connection stays open);
- ``close_mid_frame``: the header and half the body, then the connection is closed;
- ``truncated``: the header and half the body, then silence with the connection open;
- ``wrong_body_size``: the body is 16 bytes short of its image's pixels (CRC and size field
  agree with what is sent);
- ``wrong_pixel_type``: the frame goes out as uint16.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyigtl

from autobiopsy.hardware.igtl.geometry import image_to_probe_mm
from autobiopsy.hardware.igtl.protocol import HEADER_SIZE, encode_header

__all__ = ["FAULTS", "Fault", "IgtlImageServer", "image_message_bytes"]

Fault = Literal["bad_crc", "split_header", "stall", "close_mid_frame", "truncated",
                "wrong_body_size", "wrong_pixel_type"]
FAULTS: tuple[str, ...] = ("bad_crc", "split_header", "stall", "close_mid_frame", "truncated",
                           "wrong_body_size", "wrong_pixel_type")

#: Returns the next frame, or None for no frame this tick (nothing is sent).
ImageFn = Callable[[], np.ndarray | None]


def image_message_bytes(image: np.ndarray, ijk_to_ras: np.ndarray, device: str,
                        timestamp_s: float) -> bytes:
    """A whole IMAGE message (header and body) for a 2-D frame, packed by pyigtl."""
    msg = pyigtl.ImageMessage(image[np.newaxis], ijk_to_world_matrix=ijk_to_ras,
                              world_coordinate_system="ras", timestamp=timestamp_s,
                              device_name=device)
    return bytes(msg.pack())


class IgtlImageServer:
    """Streams IMAGE frames over OpenIGTLink to any number of clients (see the module
    docstring).

    Args:
        image_fn: returns the next (H, W) uint8 frame, or None to send nothing this tick;
            called from the streaming thread.
        rate_hz: frames per second.
        port: TCP port (0: any free one; read :attr:`port` after :meth:`start`).
        host: address to bind (default loopback only).
        device: IMAGE device name.
        spacing_mm, origin_px: the frames' geometry (see :func:`image_to_probe_mm`).
        clock: the header timestamp source, seconds (default ``time.time``).
    """

    def __init__(self, image_fn: ImageFn, rate_hz: float = 30.0, port: int = 0,
                 host: str = "127.0.0.1", device: str = "Image_Reference",
                 spacing_mm: Sequence[float] = (0.2, 0.2),
                 origin_px: Sequence[float] | None = None,
                 clock: Callable[[], float] = time.time) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.image_fn = image_fn
        self.rate_hz = float(rate_hz)
        self.host = host
        self.device = device
        self.spacing_mm = (float(spacing_mm[0]), float(spacing_mm[1]))
        self.origin_px = None if origin_px is None else (float(origin_px[0]),
                                                         float(origin_px[1]))
        self.clock = clock
        self.stall_s = 1.5
        self.sent = 0
        self._requested_port = port
        self._listener: socket.socket | None = None
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self._faults: list[str] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # --- construction helpers ----------------------------------------------------------------
    @classmethod
    def from_pngs(cls, folder: str | Path, **kwargs: Any) -> IgtlImageServer:
        """Stream the PNGs of ``folder`` (sorted by name, read as greyscale) in a loop."""
        import cv2

        paths = sorted(Path(folder).glob("*.png"))
        if not paths:
            raise FileNotFoundError(f"no *.png in {folder}")
        images = []
        for p in paths:
            img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise ValueError(f"cannot read {p} as an image")
            images.append(np.ascontiguousarray(img, dtype=np.uint8))
        counter = iter(range(1 << 62))
        return cls(lambda: images[next(counter) % len(images)], **kwargs)

    @classmethod
    def from_world(cls, world: Any, lock: Any = None, settings: Any = None,
                   **kwargs: Any) -> IgtlImageServer:
        """Stream the simulated probe of ``world`` (a ``SimWorld``): each frame is what the
        probe sees at the world's state when it is rendered. ``lock`` (optional) is held while
        rendering, for a world other threads step; ``settings`` is a ``SimUltrasoundConfig``."""
        import contextlib

        from autobiopsy.context import BuildContext
        from autobiopsy.hardware.sim.ultrasound import SimUltrasound, SimUltrasoundConfig

        config = settings if settings is not None else SimUltrasoundConfig()
        probe = SimUltrasound(config, BuildContext(slot="ultrasound", world=world))
        probe.connect()
        guard = lock if lock is not None else contextlib.nullcontext()

        def render() -> np.ndarray:
            with guard:
                return np.asarray(probe.frame().image)

        kwargs.setdefault("spacing_mm", config.spacing_mm)
        kwargs.setdefault("origin_px", (config.shape_px[1] / 2.0, 0.0))
        return cls(render, **kwargs)

    # --- lifecycle ---------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The bound TCP port (after :meth:`start`)."""
        if self._listener is None:
            raise RuntimeError("server not started")
        return int(self._listener.getsockname()[1])

    @property
    def client_count(self) -> int:
        """Clients connected now."""
        with self._lock:
            return len(self._clients)

    def start(self) -> IgtlImageServer:
        """Bind, listen, and start the accept and streaming threads."""
        self._listener = socket.create_server((self.host, self._requested_port), reuse_port=False)
        self._listener.settimeout(0.1)
        self._stop.clear()
        for target in (self._accept_loop, self._stream_loop):
            t = threading.Thread(target=target, daemon=True,
                                 name=f"igtl-emulator-{target.__name__}")
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        """Stop streaming and close every connection."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()
        with self._lock:
            for c in self._clients:
                c.close()
            self._clients.clear()
        if self._listener is not None:
            self._listener.close()

    def __enter__(self) -> IgtlImageServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def inject(self, fault: Fault, count: int = 1) -> None:
        """Apply ``fault`` to the next ``count`` frames."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; one of {FAULTS}")
        with self._lock:
            self._faults.extend([fault] * count)

    def drop_clients(self) -> None:
        """Close every client connection now (between frames)."""
        with self._lock:
            for c in self._clients:
                c.close()
            self._clients.clear()

    # --- threads -------------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        assert self._listener is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(2.0)
            with self._lock:
                self._clients.append(conn)

    def _stream_loop(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            wait = next_t - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                return
            next_t = max(next_t + period, time.monotonic() - period)
            with self._lock:
                fault = self._faults.pop(0) if self._faults else None
                clients = list(self._clients)
            if not clients:
                continue
            if fault == "stall":
                self._stop.wait(self.stall_s)
                next_t = time.monotonic()
                continue
            data = self._encode(fault)
            if data is None:  # no frame this tick: the fault waits for the next one
                if fault is not None:
                    with self._lock:
                        self._faults.insert(0, fault)
                continue
            for c in clients:
                self._send(c, data, fault)
            self.sent += 1

    def _encode(self, fault: str | None) -> bytes | None:
        raw = self.image_fn()
        if raw is None:
            return None
        image = np.ascontiguousarray(raw, dtype=np.uint8)
        origin = self.origin_px if self.origin_px is not None else (image.shape[1] / 2.0, 0.0)
        m = image_to_probe_mm(self.spacing_mm, origin)
        if fault == "wrong_pixel_type":
            image16 = image.astype(np.uint16)
            return image_message_bytes(image16, m, self.device, self.clock())
        data = image_message_bytes(image, m, self.device, self.clock())
        body = data[HEADER_SIZE:]
        if fault == "wrong_body_size":
            body = body[:-16]
            return encode_header("IMAGE", self.device, self.clock(), body) + body
        if fault == "bad_crc":
            crc = int.from_bytes(data[50:58], "big") ^ 0x1
            return data[:50] + crc.to_bytes(8, "big") + body
        return data

    def _send(self, conn: socket.socket, data: bytes, fault: str | None) -> None:
        try:
            if fault == "split_header":
                conn.sendall(data[:23])
                time.sleep(0.05)
                conn.sendall(data[23:])
            elif fault in ("close_mid_frame", "truncated"):
                conn.sendall(data[: HEADER_SIZE + (len(data) - HEADER_SIZE) // 2])
                if fault == "close_mid_frame":
                    self._forget(conn)
                else:
                    self._stop.wait(self.stall_s)
                    self._forget(conn)
            else:
                conn.sendall(data)
        except OSError:
            self._forget(conn)

    def _forget(self, conn: socket.socket) -> None:
        with self._lock:
            if conn in self._clients:
                self._clients.remove(conn)
        conn.close()
