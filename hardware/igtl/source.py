"""``ultrasound: plus-igtl``: B-mode frames from a PLUS server over OpenIGTLink.

A reader thread owns the socket: it reads whole, checked messages
(:class:`~autobiopsy.hardware.igtl.protocol.MessageReader`), keeps only the newest IMAGE of
the configured device with the host's ``time.monotonic()`` at its arrival, and when the
connection drops or the stream turns to garbage it closes the socket and reconnects with
exponential backoff while nobody is asking. :meth:`PlusIgtlUltrasound.frame` returns the
first frame that arrived after the call began: a stream that has stopped is a
:class:`~autobiopsy.errors.DeviceTimeout`, never an old frame.

Geometry: the IMAGE's IJK-to-RAS matrix ``M`` (mm) maps pixel (i = x, j = y) into the frame the
PLUS device sends the image in (configure PLUS to send ``Image`` to ``Probe``: then this is
``T_U^F``). ``spacing_mm`` are the lengths of its first two columns and ``origin_px`` is
the pixel that ``M`` maps to that frame's origin (least squares over the in-plane axes), so
pixel (x, y) lies at ``(x − ox)·Sx``, ``(y − oy)·Sy`` exactly as
:class:`~autobiopsy.model.UltrasoundFrame` defines it.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from typing import Any

import numpy as np

from autobiopsy.context import BuildContext
from autobiopsy.devices import UltrasoundSource
from autobiopsy.errors import DeviceDisconnected, DeviceError, DeviceTimeout, ProtocolError
from autobiopsy.hardware.igtl.config import DEFAULT_PORT, PlusIgtlConfig  # noqa: F401 (re-exported)
from autobiopsy.hardware.igtl.geometry import geometry_from_matrix
from autobiopsy.hardware.igtl.protocol import Header, MessageReader
from autobiopsy.model import UltrasoundFrame

__all__ = ["PlusIgtlConfig", "PlusIgtlUltrasound", "geometry_from_matrix", "make_ultrasound"]



class PlusIgtlUltrasound(UltrasoundSource):
    """The ``plus-igtl`` ultrasound source (see the module docstring)."""

    def __init__(self, config: PlusIgtlConfig, context: BuildContext) -> None:
        super().__init__(config, context)
        self.config: PlusIgtlConfig = config
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sock: socket.socket | None = None
        self._link_up = False
        self._latest: tuple[float, Header, Any] | None = None  # (host time, header, msg)
        self._pending: DeviceError | None = None
        self._index = 0
        self.stats: dict[str, int] = {"messages": 0, "images": 0, "reconnects": 0,
                                      "protocol_errors": 0, "disconnects": 0}

    @property
    def address(self) -> str:
        """``host:port`` of the server."""
        return f"{self.config.host}:{self.config.port}"

    def describe(self) -> dict[str, str]:
        """Model, address and the device name the frames are taken from."""
        return {"model": "PLUS server (OpenIGTLink)", "serial": "", "firmware": "",
                "address": self.address, "device": self.config.device}

    # --- lifecycle -----------------------------------------------------------------------
    def _open(self) -> socket.socket:
        try:
            sock = socket.create_connection((self.config.host, self.config.port),
                                            timeout=self.config.connect_timeout_s)
        except OSError as exc:
            raise DeviceDisconnected(f"cannot connect to {self.address}: {exc}",
                                     device=self.name) from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock

    def _connect(self) -> None:
        sock = self._open()  # the first connection is synchronous: a wrong address fails now
        self._stop.clear()
        with self._cond:
            self._sock, self._link_up, self._latest, self._pending = sock, True, None, None
        self._index = 0
        self._thread = threading.Thread(target=self._run, args=(sock,), daemon=True,
                                        name=f"plus-igtl-{self.address}")
        self._thread.start()

    def _close(self) -> None:
        self._stop.set()
        with self._cond:
            sock = self._sock
            self._cond.notify_all()
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    # --- reader thread -------------------------------------------------------------------
    def _run(self, sock: socket.socket | None) -> None:
        backoff = self.config.backoff_s
        while not self._stop.is_set():
            if sock is None:
                try:
                    sock = self._open()
                except DeviceDisconnected:
                    self._stop.wait(backoff)
                    backoff = min(2.0 * backoff, self.config.backoff_max_s)
                    continue
                backoff = self.config.backoff_s
                with self._cond:
                    self._sock, self._link_up = sock, True
                    self.stats["reconnects"] += 1
                    self._cond.notify_all()
            self._read_until_error(sock)
            sock.close()
            sock = None
            if not self._stop.is_set():
                self._stop.wait(backoff)

    def _read_until_error(self, sock: socket.socket) -> None:
        reader = MessageReader(sock, device=self.name, max_body=self.config.max_body_bytes)
        while not self._stop.is_set():
            try:
                header, message = reader.read(timeout_s=0.2,
                                              body_timeout_s=self.config.body_timeout_s)
            except DeviceTimeout:
                continue  # idle stream: frame() judges staleness
            except (DeviceDisconnected, ProtocolError) as exc:
                with self._cond:
                    self._link_up = False
                    if not self._stop.is_set():
                        self._pending = exc
                        key = ("protocol_errors" if isinstance(exc, ProtocolError)
                               else "disconnects")
                        self.stats[key] += 1
                    self._cond.notify_all()
                return
            now = time.monotonic()
            with self._cond:
                self.stats["messages"] += 1
                if header.type == "IMAGE" and header.device == self.config.device:
                    self.stats["images"] += 1
                    self._latest = (now, header, message)
                    self._cond.notify_all()

    # --- the port ------------------------------------------------------------------------
    def frame(self) -> UltrasoundFrame:
        """The first frame received after this call began.

        Raises:
            DeviceTimeout: no new frame within ``frame_timeout_s`` (a stale stream).
            DeviceDisconnected: the connection is down (the reader is reconnecting).
            ProtocolError: the stream sent a corrupt message since the last call.
        """
        self._require_connected()
        t0 = time.monotonic()
        deadline = t0 + self.config.frame_timeout_s
        with self._cond:
            while True:
                if self._pending is not None:
                    exc, self._pending = self._pending, None
                    raise exc
                if self._latest is not None and self._latest[0] >= t0:
                    host_t, header, message = self._latest
                    break
                if not self._link_up:
                    raise DeviceDisconnected(f"no connection to {self.address} "
                                             "(reconnecting)", device=self.name)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    age = ("none received" if self._latest is None
                           else f"last one {t0 - self._latest[0]:.2f} s before the call")
                    raise DeviceTimeout(f"stale stream: no {self.config.device} frame in "
                                        f"{self.config.frame_timeout_s:.2f} s ({age})",
                                        device=self.name)
                self._cond.wait(remaining)
        return self._to_frame(host_t, header, message)

    def _to_frame(self, host_t: float, header: Header, message: Any) -> UltrasoundFrame:
        image = np.asarray(message.image)
        if image.ndim == 3 and image.shape[0] == 1:
            image = image[0]
        if image.ndim != 2:
            raise ProtocolError(f"IMAGE {header.device} is not a 2-D frame: shape "
                                f"{image.shape}", device=self.name)
        spacing, origin = geometry_from_matrix(message.ijk_to_world_matrix)
        frame = UltrasoundFrame(image=np.ascontiguousarray(image, dtype=np.uint8),
                                spacing_mm=spacing, origin_px=origin,
                                timestamp=header.timestamp_s, host_time_s=host_t,
                                index=self._index)
        self._index += 1
        return frame


def make_ultrasound(config: PlusIgtlConfig, context: BuildContext) -> PlusIgtlUltrasound:
    """Factory for ``ultrasound: plus-igtl``."""
    return PlusIgtlUltrasound(config, context)
