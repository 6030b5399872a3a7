"""The plan of a comparison: which attempts run, with which seeds, into which folders, and
which of them a previous (possibly killed) comparison already finished.

Attempt *i* (0-based) of every profile runs with the run seed ``seed_base + i``; with
``phantoms = M`` it also runs on the randomised phantom ``world.params.phantom_seed = i mod M``
(the same patient for attempt *i* under every profile). Its run folder is
``DIR/attempts/<profile name>/<i>/``; the attempt is done when that folder holds
``attempt.json`` (written last, after the run ended however it ended).
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from autobiopsy.errors import ConfigError

ATTEMPT_FILE = "attempt.json"
"""Written into an attempt's run folder when the attempt has ended (its outcome)."""
PLAN_FILE = "compare.json"
"""The comparison's parameters, written into DIR."""


@dataclass(frozen=True)
class AttemptSpec:
    """One attempt: a profile run once with a given seed into its own run folder.

    Attributes:
        profile: the profile's path (absolute), as given to :func:`autobiopsy.load_profile`.
        name: the profile's ``name`` (its folder under ``attempts/``).
        index: the attempt number, 0-based, the same under every profile.
        seed: the run seed.
        phantom_seed: ``world.params.phantom_seed``, or None for the profile's own phantom.
        sets: ``dotted.key=VALUE`` overrides applied to every attempt (``--set``).
        run_dir: the run folder.
        run_report: also write the run's own ``report.html`` (the built-in ``report``
            observer; several seconds per attempt, so off unless asked).
    """

    profile: str
    name: str
    index: int
    seed: int
    phantom_seed: int | None
    sets: tuple[str, ...]
    run_dir: str
    run_report: bool = False

    def as_json(self) -> dict[str, Any]:
        """Plain data (for a worker process, a Ray task or ``attempt.json``)."""
        data = asdict(self)
        data["sets"] = list(self.sets)
        return data

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> AttemptSpec:
        """The inverse of :meth:`as_json`."""
        return cls(**{**data, "sets": tuple(data.get("sets", ()))})


@dataclass(frozen=True)
class CompareOptions:
    """What the user asked for.

    Attributes:
        profiles: profile paths or names in ``profiles/``, in table order.
        attempts: attempts per profile (>= 1).
        out_dir: the comparison folder DIR.
        phantoms: randomised phantoms to cycle through (None: the profiles' own phantom).
        seed_base: the run seed of attempt 0.
        sets: ``dotted.key=VALUE`` overrides for every attempt.
        run_reports: each attempt also writes its ``report.html``.
    """

    profiles: tuple[str, ...]
    attempts: int
    out_dir: Path
    phantoms: int | None = None
    seed_base: int = 0
    sets: tuple[str, ...] = field(default_factory=tuple)
    run_reports: bool = False


def attempt_overrides(spec: AttemptSpec) -> list[Any]:
    """The overrides one attempt's profile is loaded with: ``--set`` values, then the seed and
    the phantom seed (as :class:`autobiopsy.profiles.loader.Override`)."""
    from autobiopsy.profiles.loader import Override

    out: list[Any] = list(spec.sets)
    out.append(Override("seed", spec.seed, place="compare (attempt seed)"))
    if spec.phantom_seed is not None:
        out.append(Override("world.params.phantom_seed", spec.phantom_seed, place="--phantoms"))
    return out


def folder_name(profile_name: str) -> str:
    """The folder of a profile under ``attempts/``: its name made one safe path component."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", profile_name).strip("._") or "profile"
    return cleaned[:80]


def plan_attempts(options: CompareOptions) -> list[AttemptSpec]:
    """Every attempt of the comparison, attempt-major (attempt 0 of every profile first).

    Each profile is loaded with attempt 0's overrides, so a profile that does not exist, does
    not validate, or whose world has no ``phantom_seed`` (with ``phantoms``) is refused here,
    before anything runs.

    Raises:
        ConfigError: one line per problem (``attempts`` < 1, ``phantoms`` < 1, a profile
            that does not load, two profiles with the same name).
    """
    problems: list[str] = []
    if options.attempts < 1:
        problems.append(f"--attempts: must be at least 1 (got {options.attempts})")
    if options.phantoms is not None and options.phantoms < 1:
        problems.append(f"--phantoms: must be at least 1 (got {options.phantoms})")
    if options.seed_base < 0:
        problems.append(f"--seed-base: must be >= 0 (got {options.seed_base})")
    if not options.profiles:
        problems.append("PROFILE: give at least one profile")
    if problems:
        raise ConfigError(problems)
    from autobiopsy.profiles import load_profile
    from autobiopsy.profiles.loader import find_profile

    names: dict[str, str] = {}
    resolved: list[tuple[str, str]] = []
    for given in options.profiles:
        try:
            path = str(Path(find_profile(given)).resolve())
            probe = AttemptSpec(path, "", 0, options.seed_base,
                                0 if options.phantoms else None, tuple(options.sets), "")
            prof = load_profile(path, overrides=attempt_overrides(probe))
        except ConfigError as exc:
            problems.extend(exc.problems)
            continue
        folder = folder_name(prof.name)
        if folder in names:
            problems.append(f"{given}: its name {prof.name!r} is that of {names[folder]}; "
                            "give each compared profile its own name")
            continue
        names[folder] = given
        resolved.append((path, prof.name))
    if problems:
        raise ConfigError(problems)
    root = options.out_dir / "attempts"
    return [
        AttemptSpec(profile=path, name=name, index=i, seed=options.seed_base + i,
                    phantom_seed=None if options.phantoms is None else i % options.phantoms,
                    sets=tuple(options.sets),
                    run_dir=str(root / folder_name(name) / str(i)),
                    run_report=options.run_reports)
        for i in range(options.attempts) for path, name in resolved
    ]


def read_outcome(run_dir: str | Path) -> dict[str, Any] | None:
    """The outcome an ended attempt wrote into its folder, or None when the attempt has not
    ended (no ``attempt.json``, or one that does not parse: a half-written attempt)."""
    path = Path(run_dir) / ATTEMPT_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and "status" in data else None


def pending(plan: list[AttemptSpec]) -> list[AttemptSpec]:
    """The attempts of ``plan`` that have not ended yet (to run, or to redo)."""
    return [a for a in plan if read_outcome(a.run_dir) is None]
