"""The typed error families. Every error a stage or device may raise derives from
:class:`AutobiopsyError`; the engine maps each family to a safe action (stop the arm, retract
the needle, keep what was recorded) and names the failing step in the report.

A plugin must let only its kind's family (plus :class:`DeviceError` for device calls) escape;
the conformance kit checks this.
"""

from __future__ import annotations


class AutobiopsyError(Exception):
    """Base of every error the framework and its plugins raise on purpose."""


# --- user input -----------------------------------------------------------------------------
class ConfigError(AutobiopsyError):
    """A profile or a component's parameters are invalid.

    ``problems`` holds one ``FILE:LINE: dotted.key: message`` string per error.
    """

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class PluginError(AutobiopsyError):
    """A plugin is unknown, broken or registers a conflicting component."""


# --- devices --------------------------------------------------------------------------------
class DeviceError(AutobiopsyError):
    """A device misbehaved. ``device`` names it."""

    def __init__(self, message: str, device: str = "") -> None:
        self.device = device
        super().__init__(f"{device}: {message}" if device else message)


class DeviceTimeout(DeviceError):
    """A device did not answer in time."""


class DeviceDisconnected(DeviceError):
    """The link to a device dropped, or the device was used before ``connect()``."""


class ProtocolError(DeviceError):
    """A device answered something the protocol does not allow (garbage, bad checksum)."""


class DeviceFault(DeviceError):
    """The device reported an error of its own (hardware alert, refused command)."""


# --- motion and safety ----------------------------------------------------------------------
class ControlError(AutobiopsyError):
    """A motion could not be carried out safely."""


class ForceLimitExceeded(ControlError):
    """The contact force passed the safety threshold; the arm has been stopped."""

    def __init__(self, force_n: float, limit_n: float) -> None:
        self.force_n = force_n
        self.limit_n = limit_n
        super().__init__(f"contact force {force_n:.2f} N exceeds the {limit_n:.2f} N limit")


class ContactLost(ControlError):
    """The probe lost skin contact where contact was required."""


class WorkspaceViolation(ControlError):
    """A commanded or reached pose lies outside the safety workspace."""


class JointLimitExceeded(ControlError):
    """A joint reached or was commanded beyond its position, velocity or torque limit."""


class TrackingError(ControlError):
    """The arm deviated from the commanded motion by more than allowed."""


class TargetUnreachable(ControlError):
    """No joint configuration reaches the requested pose (IK failed, or outside reach)."""


# --- stages ---------------------------------------------------------------------------------
class StageError(AutobiopsyError):
    """A processing stage could not produce its result."""


class KeypointsNotFound(StageError):
    """The landmarks were not found in the RGB-D capture."""


class RegistrationFailed(StageError):
    """Atlas-to-patient registration did not converge or is implausible."""


class PlanningFailed(StageError):
    """No scan path (or needle plan) could be made."""


class DetectionFailed(StageError):
    """A lesion detector could not process a frame."""


class ClusteringFailed(StageError):
    """The clusterer could not process the points."""


class NeedleError(AutobiopsyError):
    """The needle could not be planned, aligned or inserted."""


class EvaluationFailed(StageError):
    """The targeting error could not be measured."""


class CalibrationError(StageError):
    """A calibration could not be carried out or gives no usable result (e.g. too few usable
    views); the message says how many views were usable and how many are needed."""


class Interrupted(AutobiopsyError):
    """The run was interrupted by the operator (Ctrl-C)."""
