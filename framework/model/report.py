"""The run report: what every stage did, timed, and what the procedure achieved."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from autobiopsy.model.perception import Lesion
from autobiopsy.model.planning import Insertion, NeedlePlan, RegistrationResult, TargetingResult
from autobiopsy.model.truth import TruthSummary

StepStatus = Literal["running", "ok", "failed", "skipped", "interrupted"]
RunStatus = Literal["running", "completed", "partial", "failed", "interrupted"]


class StepRecord(BaseModel):
    """One workflow step.

    Attributes:
        step: step name (``capture``, ``registration``, ``scan``, ...).
        status: running (while it runs: a killed run never shows it ok), ok, failed,
            skipped or interrupted.
        started_at: wall-clock start, seconds since the run began.
        wall_s: wall-clock duration, seconds.
        cpu_s: CPU time (user + system, all threads of the process) the step took, seconds;
            unlike ``wall_s`` it does not grow when other processes load the machine.
        device_s: duration on the arm's clock (simulated time in simulation), seconds.
        summary: small JSON-able facts about the result (counts, errors, file names).
        error_type, error: the exception's class name and message when it failed.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    step: str
    status: StepStatus = "ok"
    started_at: float = 0.0
    wall_s: float = 0.0
    cpu_s: float | None = None
    device_s: float | None = None
    summary: dict[str, Any] = Field(default_factory=dict)
    error_type: str | None = None
    error: str | None = None


class ContactSummary(BaseModel):
    """Probe–skin contact over the scan (the figures a reader of the paper's Table I needs).

    Attributes:
        force_mean_n, force_sd_n, force_max_n: contact force along the probe axis over the
            scan's motions (time-weighted; the SD pools within- and between-motion spread).
        frames_out_of_contact: share of scan frames taken without skin contact, in [0, 1].
        path_out_of_contact: share of the scan's control steps without contact, in [0, 1].
        scan_time_s: the scan's motions on the arm's clock, seconds.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    force_mean_n: float = 0.0
    force_sd_n: float = Field(default=0.0, ge=0.0)
    force_max_n: float = 0.0
    frames_out_of_contact: float = Field(default=0.0, ge=0.0, le=1.0)
    path_out_of_contact: float = Field(default=0.0, ge=0.0, le=1.0)
    scan_time_s: float = Field(default=0.0, ge=0.0)


REPORT_SCHEMA_VERSION = 3
"""Version of the ``report.json`` layout (2: provenance, ``running`` steps, evaluator names;
3: the ``contact`` block, lesion support, insertion time from the start of the move)."""


class TrialReport(BaseModel):
    """The JSON report of one run (``report.json``). Lengths in metres unless the key says mm.

    Attributes:
        profile: profile name; seed: the run's seed.
        status: running (written while the run goes), completed, partial (the profile configures
            only part of the workflow), failed or interrupted.
        failed_step: the step that raised, when failed; error_type, error: what it raised.
        safe_actions: what the engine did to make the rig safe after a failure.
        steps: every step in the order run.
        registration, lesions, plans, insertions, results: stage results as they came.
        frames: ultrasound frames acquired; frames_in_contact: those with skin contact.
        contact: force and contact over the scan (:class:`ContactSummary`).
        components: slot -> "plugin (distribution version)".
        truth: in simulation, how perception compares with the truth (``assessment`` step):
            liver centroid error, lesion matching counts, each target's outcome; None in the
            lab or when no evaluator can assess.
        schema_version: the layout version (:data:`REPORT_SCHEMA_VERSION`).
        provenance: package version, git commit (from a checkout) and the versions of the
            libraries that shape results.
    """

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, allow_inf_nan=False)

    schema_version: int = REPORT_SCHEMA_VERSION
    profile: str
    seed: int
    provenance: dict[str, str] = Field(default_factory=dict)
    status: RunStatus = "running"
    failed_step: str | None = None
    error_type: str | None = None
    error: str | None = None
    safe_actions: list[str] = Field(default_factory=list)
    started: str = ""
    wall_s: float = 0.0
    steps: list[StepRecord] = Field(default_factory=list)
    registration: RegistrationResult | None = None
    frames: int = 0
    frames_in_contact: int = 0
    contact: ContactSummary | None = None
    detections: int = 0
    lesions: list[Lesion] = Field(default_factory=list)
    plans: list[NeedlePlan] = Field(default_factory=list)
    insertions: list[Insertion] = Field(default_factory=list)
    results: list[TargetingResult] = Field(default_factory=list)
    components: dict[str, str] = Field(default_factory=dict)
    artifacts: dict[str, str] = Field(default_factory=dict)
    truth: TruthSummary | None = None
