"""Fixtures: a KST emulator on loopback, a client and an arm connected to it."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from autobiopsy.context import BuildContext
from autobiopsy.hardware.kst.arm import KstArm, KstArmConfig
from autobiopsy.hardware.kst.client import KstClient
from autobiopsy.hardware.kst.emulator import KstEmulator

# Short read timeouts keep the silence tests quick; they assert only which error is raised.
# 0.75 s: 0.25 s was missed on a loaded 2-core machine running the suite on two workers.
TIMEOUT_S = 0.75


@pytest.fixture
def make_emulator() -> Iterator[Callable[..., KstEmulator]]:
    started: list[KstEmulator] = []

    def make(**kwargs: Any) -> KstEmulator:
        emu = KstEmulator(**kwargs).start()
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.close()


@pytest.fixture
def emulator(make_emulator: Callable[..., KstEmulator]) -> KstEmulator:
    return make_emulator()


@pytest.fixture
def client(emulator: KstEmulator) -> Iterator[KstClient]:
    c = KstClient(*emulator.address, timeout_s=TIMEOUT_S)
    c.connect()
    yield c
    c.close()


def arm_for(emu: KstEmulator, **params: Any) -> KstArm:
    host, port = emu.address
    cfg = KstArmConfig(host=host, port=port, pace=False, timeout_s=TIMEOUT_S, **params)
    return KstArm(cfg, BuildContext(slot="arm"))


def commands(emu: KstEmulator) -> list[str]:
    """The command names the emulator received, in order."""
    return [e.line.split("_", 1)[0] for e in emu.wire_log if e.direction == "rx"]
