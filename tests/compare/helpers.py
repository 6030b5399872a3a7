"""Tiny profiles for the compare tests and a synthetic attempt writer.

- :func:`fake_profiles`: two profiles of the test fakes (``tests.fakes``), a run of which takes
  milliseconds; they need the ``registry`` fixture (the fakes installed as the process-wide
  registry) or :mod:`tests.compare.run_fakes_compare` in a subprocess.
- :func:`sim_profiles`: the shipped simulated profiles ended after the camera capture (a few
  seconds each on the real plugins, for the Ray test).
- :func:`write_attempt`: an attempt folder with a hand-written ``report.json``, to check the
  summary's arithmetic against figures computed here.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from tests import fakes

ROOT = Path(__file__).resolve().parents[2]


def fake_profiles(tmp_path: Path, b_params: dict[str, dict[str, Any]] | None = None,
                  a_params: dict[str, dict[str, Any]] | None = None) -> list[Path]:
    """Profiles ``fake-a`` and ``fake-b`` of the fakes; ``*_params`` map a slot kind to the
    fake's parameters (``{"clusterer": {"fail": True}}``)."""
    paths = []
    for name, params in (("fake-a", a_params or {}), ("fake-b", b_params or {})):
        data = fakes.full_profile_data(**params)
        data["name"] = name
        path = tmp_path / f"{name}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        paths.append(path)
    return paths


def sim_profiles(tmp_path: Path, stop_after: str = "capture") -> list[Path]:
    """``sim-position`` and ``sim-impedance`` ending after ``stop_after``, nothing saved."""
    paths = []
    for base in ("sim-position", "sim-impedance"):
        data = {"extends": str(ROOT / "profiles" / f"{base}.yaml"), "name": f"tiny-{base}",
                "workflow": {"stop_after": stop_after, "save_frames": "none",
                             "volume_voxel_mm": 0}}
        path = tmp_path / f"tiny-{base}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        paths.append(path)
    return paths


def result(label: int, true_label: int | None, error_mm: float | None, hit: bool,
           target_mm: tuple[float, float, float], match: str = "matched") -> dict[str, Any]:
    """One ground-truth ``TargetingResult`` as ``report.json`` holds it."""
    return {"lesion_label": label, "error_m": None if error_mm is None else error_mm / 1e3,
            "target_true": [c / 1e3 for c in target_mm], "hit": hit, "method": "ground-truth",
            "evaluator": "ground-truth", "match": match, "true_label": true_label}


def write_attempt(run_dir: Path, spec: dict[str, Any], results: list[dict[str, Any]],
                  durations: dict[int, float], successes: list[int],
                  contact: dict[str, float] | None, frames: tuple[int, int],
                  status: str = "completed", missed: int = 0) -> None:
    """An ended attempt: ``attempt.json`` and a ``report.json`` with the given results,
    insertion durations (label -> s), successful labels, contact block and (frames, in
    contact)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    matches = [{"status": r["match"], "estimate_label": r["lesion_label"],
                "true_label": r["true_label"]} for r in results]
    matches += [{"status": "missed", "estimate_label": None, "true_label": 9}] * missed
    report = {
        "status": status, "frames": frames[0], "frames_in_contact": frames[1],
        "contact": contact, "results": results,
        "insertions": [{"plan": {"lesion_label": k}, "duration_s": v}
                       for k, v in durations.items()],
        "lesions": [{"label": r["lesion_label"]} for r in results],
        "truth": {"matches": matches,
                  "matched": sum(r["match"] == "matched" for r in results),
                  "missed": missed,
                  "false_lesions": sum(r["match"] == "false_lesion" for r in results),
                  "targets": [{"lesion_label": r["lesion_label"],
                               "success": r["lesion_label"] in successes} for r in results],
                  "successes": len(successes)},
    }
    (run_dir / "report.json").write_text(json.dumps(report))
    outcome = {**spec, "status": status, "failed_step": "needles" if status == "failed" else None,
               "error_type": "NeedleError" if status == "failed" else None,
               "error": "stuck" if status == "failed" else None, "wall_s": 1.0, "host": "h"}
    (run_dir / "attempt.json").write_text(json.dumps(outcome))
