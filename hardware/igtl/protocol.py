"""OpenIGTLink framing: the 58-byte header, its CRC-64, a bounded socket reader and IMAGE
validation; pyigtl's message classes pack and unpack the bodies.

Header (big-endian, 58 bytes): version u16 (1; 2 adds a 12-byte extended header and metadata
to the body), type char[12], device name char[20], timestamp u64 (high 32 bits seconds since
1970, low 32 bits binary fraction), body size u64, CRC-64 ECMA-182 of the body
(poly 0x42F0E1EBA9EA3693, init 0, not reflected, no final xor).

Everything a peer sends is checked before it is used: the version, the body size against a
bound (so a corrupt size cannot make the reader allocate gigabytes), the CRC, and for IMAGE the
scalar type, the sizes and the pixel byte count against the body. A violation is a
:class:`~autobiopsy.errors.ProtocolError`; a peer that closes mid-message is
:class:`~autobiopsy.errors.DeviceDisconnected`.
"""

from __future__ import annotations

import socket
import struct
from dataclasses import dataclass
from typing import Any

import crcmod
import numpy as np
import pyigtl

from autobiopsy.errors import DeviceDisconnected, DeviceTimeout, ProtocolError
from autobiopsy.hardware.igtl.config import MAX_BODY_BYTES

__all__ = [
    "HEADER_SIZE",
    "IMAGE_HEADER_SIZE",
    "MAX_BODY_BYTES",
    "Header",
    "MessageReader",
    "crc64",
    "decode_message",
    "encode_header",
    "frac_to_seconds",
    "parse_header",
    "seconds_to_frac",
]

HEADER_SIZE = 58
IMAGE_HEADER_SIZE = 72
EXTENDED_HEADER_SIZE = 12
_HEADER = struct.Struct(">H12s20sIIQQ")
_IMAGE_HEADER = struct.Struct(">HBBBBHHH12fHHHHHH")
_EXTENDED = struct.Struct(">HHII")
_UINT8 = 3
_SCALAR_BYTES = {2: 1, 3: 1, 4: 2, 5: 2, 6: 4, 7: 4, 10: 4, 11: 8}

crc64 = crcmod.mkCrcFun(0x142F0E1EBA9EA3693, rev=False, initCrc=0, xorOut=0)
"""CRC-64 ECMA-182 of ``bytes`` as the header carries it (an ``int``)."""


def frac_to_seconds(frac: int) -> float:
    """The header's 32-bit binary fraction of a second as seconds (``frac / 2**32``)."""
    return frac / 4294967296.0


def seconds_to_frac(fraction_s: float) -> int:
    """Seconds in [0, 1) as the header's 32-bit binary fraction."""
    return min(round(fraction_s * 4294967296.0), 0xFFFFFFFF)


@dataclass(frozen=True)
class Header:
    """One parsed header.

    Attributes:
        version: 1 or 2 (2: the body starts with a 12-byte extended header).
        type: message type (``IMAGE``, ``TRANSFORM``, ...).
        device: device name (PLUS: ``Image_Reference``).
        timestamp_s: sender's clock, seconds since 1970 (0.0 when the sender sets none).
        body_size: body length, bytes.
        crc: CRC-64 of the body.
    """

    version: int
    type: str
    device: str
    timestamp_s: float
    body_size: int
    crc: int

    def fields(self) -> dict[str, Any]:
        """The header as pyigtl's ``MessageBase.unpack`` takes it."""
        return {"header_version": self.version, "message_type": self.type,
                "device_name": self.device, "timestamp": self.timestamp_s,
                "body_size": self.body_size}


def _text(raw: bytes, what: str) -> str:
    text = raw.split(b"\0", 1)[0]
    try:
        return text.decode("ascii").rstrip(" ")
    except UnicodeDecodeError:
        raise ProtocolError(f"{what} is not ASCII: {raw!r}") from None


def parse_header(data: bytes, max_body: int = MAX_BODY_BYTES) -> Header:
    """Parse and check a 58-byte header.

    Raises:
        ProtocolError: wrong length, a version other than 1 or 2, a non-ASCII type or device
            name, an empty type, or a body size over ``max_body`` bytes.
    """
    if len(data) != HEADER_SIZE:
        raise ProtocolError(f"header must be {HEADER_SIZE} bytes, got {len(data)}")
    version, mtype, device, sec, frac, size, crc = _HEADER.unpack(data)
    if version not in (1, 2):
        raise ProtocolError(f"header version must be 1 or 2, got {version}")
    type_name = _text(mtype, "message type")
    if not type_name:
        raise ProtocolError("empty message type")
    if size > max_body:
        raise ProtocolError(f"body size {size} bytes exceeds the bound of {max_body} bytes "
                            f"({type_name} from {_text(device, 'device name')!r})")
    if version == 2 and size < EXTENDED_HEADER_SIZE:
        raise ProtocolError(f"version 2 body of {size} bytes has no extended header")
    return Header(version=version, type=type_name, device=_text(device, "device name"),
                  timestamp_s=sec + frac_to_seconds(frac), body_size=size, crc=crc)


def encode_header(mtype: str, device: str, timestamp_s: float, body: bytes,
                  version: int = 1, crc: int | None = None) -> bytes:
    """A 58-byte header for ``body`` (``crc`` overrides the computed CRC: fault injection)."""
    sec = int(timestamp_s)
    return _HEADER.pack(version, mtype.encode("ascii"), device.encode("ascii"), sec,
                        seconds_to_frac(timestamp_s - sec), len(body),
                        crc64(body) if crc is None else crc)


def _content(header: Header, body: bytes) -> bytes:
    """The body without the V2 extended header and metadata (checked against the body)."""
    if header.version == 1:
        return body
    ext_size, meta_header, meta_body, _ = _EXTENDED.unpack_from(body)
    end = len(body) - meta_header - meta_body
    if ext_size < EXTENDED_HEADER_SIZE or end < ext_size:
        raise ProtocolError(f"extended header of {ext_size} bytes with {meta_header} + "
                            f"{meta_body} bytes of metadata does not fit a body of {len(body)}")
    return body[ext_size:end]


def check_image(content: bytes, pixel_types: tuple[int, ...] = (_UINT8,)) -> None:
    """Check an IMAGE content (body without V2 parts) before pyigtl unpacks it.

    Raises:
        ProtocolError: shorter than its 72-byte image header, a scalar type not in
            ``pixel_types`` (IGTL codes, 3 = uint8), a component count other than 1, a zero
            size, a sub-volume (PLUS sends whole frames), or pixel bytes that disagree with
            the sizes.
    """
    if len(content) < IMAGE_HEADER_SIZE:
        raise ProtocolError(f"IMAGE body of {len(content)} bytes is shorter than its "
                            f"{IMAGE_HEADER_SIZE}-byte image header")
    v = _IMAGE_HEADER.unpack_from(content)
    components, scalar, size, offset, sub = v[1], v[2], v[5:8], v[20:23], v[23:26]
    if scalar not in pixel_types:
        raise ProtocolError(f"IMAGE pixel type must be one of {pixel_types} (3 = uint8), "
                            f"got {scalar}")
    if components != 1:
        raise ProtocolError(f"IMAGE must have 1 component (B-mode), got {components}")
    if min(size) == 0:
        raise ProtocolError(f"IMAGE size {size} has a zero axis")
    if tuple(offset) != (0, 0, 0) or tuple(sub) != tuple(size):
        raise ProtocolError(f"IMAGE sub-volume offset {offset} size {sub} of {size} is not "
                            "supported")
    expected = int(np.prod(size)) * _SCALAR_BYTES.get(scalar, 1)
    got = len(content) - IMAGE_HEADER_SIZE
    if got != expected:
        raise ProtocolError(f"IMAGE {size} of type {scalar} needs {expected} pixel bytes, "
                            f"got {got}")


_BODY_SIZES = {"TRANSFORM": 48}


def decode_message(header: Header, body: bytes) -> Any:
    """Check ``body`` against ``header`` (size, CRC, per-type layout) and unpack it with
    pyigtl's message class. Returns None for a type pyigtl does not decode (skipped).

    Raises:
        ProtocolError: a CRC mismatch, a wrong body size, or a malformed body.
    """
    if len(body) != header.body_size:
        raise ProtocolError(f"{header.type} body is {len(body)} bytes, header says "
                            f"{header.body_size}")
    crc = crc64(body)
    if crc != header.crc:
        raise ProtocolError(f"{header.type} from {header.device!r}: CRC-64 mismatch "
                            f"(header {header.crc:#018x}, body {crc:#018x})")
    content = _content(header, body)
    if header.type == "IMAGE":
        check_image(content)
    elif header.type in _BODY_SIZES and len(content) != _BODY_SIZES[header.type]:
        raise ProtocolError(f"{header.type} body must be {_BODY_SIZES[header.type]} bytes, "
                            f"got {len(content)}")
    message = pyigtl.MessageBase.create_message(header.type)
    if message is None:
        return None
    try:
        message.unpack(header.fields(), body)
    except (struct.error, ValueError, KeyError, UnicodeDecodeError, TypeError) as exc:
        raise ProtocolError(f"malformed {header.type} body: {exc}") from None
    return message


class MessageReader:
    """Reads whole, checked messages from a connected socket.

    Args:
        sock: a connected stream socket; its timeout is set per read.
        device: name used in errors.
        max_body: bound on the body size, bytes.
    """

    def __init__(self, sock: socket.socket, device: str = "", max_body: int = MAX_BODY_BYTES
                 ) -> None:
        self.sock = sock
        self.device = device
        self.max_body = max_body

    def _recv_exact(self, n: int, timeout_s: float, started: bool) -> bytes:
        buf = bytearray()
        self.sock.settimeout(timeout_s)
        while len(buf) < n:
            try:
                chunk = self.sock.recv(min(n - len(buf), 1 << 20))
            except TimeoutError:
                if buf or started:
                    raise ProtocolError(f"truncated message: {len(buf)} of {n} bytes before "
                                        f"a {timeout_s:.2f} s silence",
                                        device=self.device) from None
                raise DeviceTimeout(f"no data for {timeout_s:.2f} s",
                                    device=self.device) from None
            except OSError as exc:
                raise DeviceDisconnected(f"connection error: {exc}",
                                         device=self.device) from None
            if not chunk:
                where = "mid-message" if (buf or started) else "between messages"
                raise DeviceDisconnected(f"peer closed the connection {where}",
                                         device=self.device)
            buf += chunk
        return bytes(buf)

    def read_raw(self, timeout_s: float, body_timeout_s: float = 1.0) -> tuple[Header, bytes]:
        """The next message as ``(header, body)``, the body's size and CRC-64 checked (its
        layout is not: for a type pyigtl cannot decode, such as POLYDATA).

        Raises:
            DeviceTimeout, DeviceDisconnected, ProtocolError: as :meth:`read`.
        """
        first = self._recv_exact(1, timeout_s, started=False)
        raw = first + self._recv_exact(HEADER_SIZE - 1, body_timeout_s, started=True)
        try:
            header = parse_header(raw, self.max_body)
        except ProtocolError as exc:
            raise ProtocolError(str(exc), device=self.device) from None
        body = self._recv_exact(header.body_size, body_timeout_s, started=True)
        crc = crc64(body)
        if crc != header.crc:
            raise ProtocolError(f"{header.type} from {header.device!r}: CRC-64 mismatch "
                                f"(header {header.crc:#018x}, body {crc:#018x})",
                                device=self.device)
        return header, body

    def read(self, timeout_s: float, body_timeout_s: float = 1.0) -> tuple[Header, Any]:
        """The next message as ``(header, pyigtl message or None)``.

        Args:
            timeout_s: how long to wait for a header to begin, seconds.
            body_timeout_s: the longest silence inside one message, seconds (then the message
                is truncated).

        Raises:
            DeviceTimeout: nothing began within ``timeout_s``.
            DeviceDisconnected: the peer closed the connection.
            ProtocolError: a bad header, CRC or body, or a message cut short.
        """
        header, body = self.read_raw(timeout_s, body_timeout_s)
        try:
            return header, decode_message(header, body)
        except ProtocolError as exc:
            raise ProtocolError(str(exc), device=self.device) from None
