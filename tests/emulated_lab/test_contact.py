"""Skin contact of a scan frame inferred from the arm's force along the probe axis when neither
the probe nor the arm reports it (PLUS and the KST server on the lab): `force_contact`."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from autobiopsy.devices import Capability
from autobiopsy.engine.steps.scan import force_contact
from autobiopsy.testing.fakes import FakeArm

CONTROLLER = SimpleNamespace(config=SimpleNamespace(contact_threshold_n=0.5))


@pytest.fixture()
def arm():
    a = FakeArm()
    a.connect()
    yield a
    a.close()


def _state(arm, push_n: float, lateral_n: float = 0.0):
    """The arm's state with ``push_n`` into the skin along the probe axis (the skin's
    reaction, so the wrench points back along -z_U) and ``lateral_n`` across it, N."""
    st = arm.state()
    T_U = np.asarray(st.flange_pose.matrix) @ np.asarray(arm.tool.T_E_U.matrix)
    wrench = np.zeros(6)
    wrench[:3] = -push_n * T_U[:3, 2] + lateral_n * T_U[:3, 0]
    return st.model_copy(update={"wrench": wrench, "in_contact": None})


def test_contact_is_the_axial_force_above_the_controllers_threshold(arm):
    assert force_contact(arm, _state(arm, 2.0), CONTROLLER) is True
    assert force_contact(arm, _state(arm, 0.4), CONTROLLER) is False
    # a lateral force alone (the probe dragged sideways, off the skin) is not contact
    assert force_contact(arm, _state(arm, 0.0, lateral_n=5.0), CONTROLLER) is False
    # pulled away from the skin: negative axial force
    assert force_contact(arm, _state(arm, -3.0), CONTROLLER) is False


def test_contact_stays_unknown_without_force_sensing_or_a_threshold(arm):
    assert force_contact(arm, _state(arm, 2.0), SimpleNamespace(config=None)) is None
    assert force_contact(arm, _state(arm, 2.0), None) is None
    blind = FakeArm()
    blind.capabilities = frozenset({Capability.JOINT_POSITION})  # type: ignore[misc]
    assert force_contact(blind, _state(arm, 2.0), CONTROLLER) is None
