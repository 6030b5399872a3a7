"""Parameters of the ``replay`` devices (a light module: ``autobiopsy validate`` imports it)."""

from __future__ import annotations

from pydantic import Field

from autobiopsy.model import Config


class ReplayConfig(Config):
    """Where a ``replay`` device finds its recording.

    Attributes:
        path: a run folder made with ``autobiopsy run --record`` (or its ``recording/``
            folder); relative to the working directory. None: the recording of the rig's
            ``world: replay``, which is the ``replay`` ultrasound's path unless the world
            names one, so ``--set devices.ultrasound.params.path=RUN`` points the whole rig at
            a run.
    """

    path: str | None = Field(
        default=None,
        description="a --record run folder (or its recording/ folder); None: the replay "
                    "world's (the replay ultrasound's path)")


class ReplayArmConfig(ReplayConfig):
    """The replay arm's parameters.

    Attributes:
        control_period_s: the period of one servo call, seconds (each call moves the arm's
            clock on by it; the recorded states carry the recorded clock).
    """

    control_period_s: float = Field(default=1e-3, gt=0, le=0.1)
