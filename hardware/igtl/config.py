"""Parameters of the PLUS/OpenIGTLink ultrasound source and the protocol bounds they use, in a
module of their own: ``autobiopsy validate`` imports them without pyigtl."""

from __future__ import annotations

from pydantic import Field

from autobiopsy.model import Config

MAX_BODY_BYTES = 64 * 1024 * 1024  # a 4096 × 4096 RGBA frame; PLUS B-mode frames are < 1 MB


DEFAULT_PORT = 18944


class PlusIgtlConfig(Config):
    """Where the PLUS server is and how long to wait for it.

    Attributes:
        host, port: the PLUS OpenIGTLink server (PLUS default port 18944).
        device: IMAGE device name to take frames from (PLUS: ``Image_Reference``).
        frame_timeout_s: longest wait in ``frame()`` for a frame newer than the call, s.
        connect_timeout_s: TCP connect timeout, s.
        body_timeout_s: longest silence inside one message before it counts as truncated, s.
        backoff_s, backoff_max_s: first and longest pause between reconnect attempts, s
            (doubled after each failure).
        max_body_bytes: bound on a message body, bytes.
    """

    host: str = "127.0.0.1"
    port: int = Field(default=DEFAULT_PORT, ge=1, le=65535)
    device: str = Field(default="Image_Reference", min_length=1, max_length=20)
    frame_timeout_s: float = Field(default=1.0, gt=0, le=60)
    connect_timeout_s: float = Field(default=2.0, gt=0, le=60)
    body_timeout_s: float = Field(default=1.0, gt=0, le=60)
    backoff_s: float = Field(default=0.05, gt=0, le=10)
    backoff_max_s: float = Field(default=2.0, gt=0, le=60)
    max_body_bytes: int = Field(default=MAX_BODY_BYTES, ge=1024, le=1 << 30)
