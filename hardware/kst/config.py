"""Parameters of the KST arm adapter, in a module of their own: ``autobiopsy validate`` imports
them without pinocchio."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from autobiopsy.hardware.kst.client import DEFAULT_PORT
from autobiopsy.model import Config


class KstArmConfig(Config):
    """Parameters of ``arm: kst-iiwa``.

    Attributes:
        host, port: the KST server (lab default 172.31.1.147:30001).
        timeout_s: read timeout of every command, seconds (the MATLAB client uses 3 s).
        connect_timeout_s: TCP connect timeout, seconds.
        servo_period_s: period of one joint-position (direct servo) set-point, seconds.
        impedance_period_s: period of one impedance set-point, seconds (the server's
            impedance loop takes a set-point every ~30 ms; faster ones are overwritten).
        impedance_end_timeout_s: how long the second ``done`` of an impedance stop may take.
        pace: block each servo call until its period ends (off only against an emulator on
            a virtual clock).
        feedback: ``force_and_joints`` (force and joints every period) or ``joints``
            (``jpJP_`` only; the arm then declares no force sensing).
    """

    host: str = "172.31.1.147"
    port: int = Field(default=DEFAULT_PORT, ge=1, le=65535)
    timeout_s: float = Field(default=1.0, gt=0, le=30)
    connect_timeout_s: float = Field(default=5.0, gt=0, le=60)
    servo_period_s: float = Field(default=0.005, ge=0.001, le=0.1)
    impedance_period_s: float = Field(default=0.030, ge=0.001, le=0.2)
    impedance_end_timeout_s: float = Field(default=2.0, gt=0, le=30)
    pace: bool = True
    feedback: Literal["force_and_joints", "joints"] = "force_and_joints"
