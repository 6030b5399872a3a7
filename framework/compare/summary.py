"""The figures of a comparison, from the attempts' run folders: ``summary.json``,
``table.md`` (laid out like the paper's Table I) and ``attempts.csv``.

Everything is read back from the folders (``attempt.json``, ``report.json`` and
``force_trace.csv``), never from the processes that ran them, so a resumed comparison, the
local executor and the Ray executor give the same summary for the same seeds; ``summary.json``
holds nothing that depends on where or how fast an attempt ran (wall times and hosts are in
``attempts.csv``).

Targeting figures are the ground truth's (``method == "ground-truth"``; every result when no
evaluator reads the truth): the error is the distance from the true target centre to the
needle line, in mm. A **target** is a true lesion (``true_label``), on the phantom the attempt
ran on; its coordinates are the mean of the true centres the evaluator measured to (base frame
B, mm). The **time** per target is the insertion's ``duration_s`` (from the start of the move
to the probe pose to the end of the insertion, arm clock: the paper's time per target).
**Successes** are the report's ``truth.successes`` (matched, needle visible, hit); **true
targets** are the true lesions of the phantom (matched + missed in the truth block).
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autobiopsy.compare.attempt import read_force_trace
from autobiopsy.compare.plan import AttemptSpec, read_outcome

SUMMARY_SCHEMA = 1
FAILED = ("failed", "error")
"""Outcome statuses counted as failed attempts."""


@dataclass
class AttemptData:
    """What one attempt left: its spec, outcome (None: not run yet), report (parsed
    ``report.json``, None when absent) and force trace (time s, force N, contact)."""

    spec: AttemptSpec
    outcome: dict[str, Any] | None
    report: dict[str, Any] | None
    force: list[tuple[float, float, int]] = field(default_factory=list)


def collect(plan: list[AttemptSpec]) -> list[AttemptData]:
    """Read every attempt of ``plan`` from its folder."""
    out = []
    for spec in plan:
        report = None
        path = Path(spec.run_dir) / "report.json"
        if path.exists():
            try:
                report = json.loads(path.read_text(encoding="utf-8"))
            except ValueError:
                report = None
        out.append(AttemptData(spec, read_outcome(spec.run_dir), report,
                               read_force_trace(spec.run_dir)))
    return out


def truth_results(report: dict[str, Any]) -> list[dict[str, Any]]:
    """The ground truth's results of a report (every result when none is the ground truth)."""
    results = report.get("results") or []
    gt = [r for r in results if r.get("method") == "ground-truth"]
    return gt or list(results)


def _mean(xs: list[float]) -> float | None:
    return round(statistics.fmean(xs), 4) if xs else None


def _sd(xs: list[float]) -> float | None:
    return round(statistics.stdev(xs), 4) if len(xs) > 1 else None


SAME_TARGET_MM = 5.0
"""Two needles aimed at true lesions of the same label on the same phantom whose true centres
are this close (mm) went into the same target."""


def needles_of(data: AttemptData) -> list[tuple[dict[str, Any], int]]:
    """The attempt's ground-truth results aimed at a true lesion, with that lesion's label."""
    report = data.report or {}
    truth = report.get("truth") or {}
    true_of = {m["estimate_label"]: m["true_label"] for m in truth.get("matches") or []
               if m.get("estimate_label") is not None and m.get("true_label") is not None}
    out = []
    for r in truth_results(report):
        label = r.get("true_label")
        if label is None:
            label = true_of.get(r["lesion_label"])
        if label is not None and r.get("match") != "false_lesion":
            out.append((r, int(label)))
    return out


def identify_targets(data: list[AttemptData]) -> dict[tuple[str, int, int], str]:
    """Name the targets across every profile and attempt: (profile, attempt, estimate label)
    -> ``T<k>`` (``p<seed>/T<k>`` on the randomised phantom ``seed``).

    The simulated phantom places its targets from the run's seed unless the profile fixes them
    (``lesion_offsets_m``) or a phantom seed is given, so a true label alone does not name a
    target. Two needles go into the same target when they are on the same phantom seed, aim at
    the same true label and their true centres are within :data:`SAME_TARGET_MM`; targets are
    numbered in order of first appearance (attempt, then profile order), so attempt *i* of
    every mode names its targets alike.
    """
    groups: list[tuple[int | None, int, list[list[float]], str]] = []
    counters: dict[int | None, int] = {}
    names: dict[tuple[str, int, int], str] = {}
    for d in sorted(data, key=lambda d: d.spec.index):  # stable: profile order kept
        if d.outcome is None:
            continue
        seed = d.spec.phantom_seed
        for r, label in needles_of(d):
            xyz = [1e3 * c for c in r["target_true"]]
            found = None
            for g_seed, g_label, pts, name in groups:
                if g_seed != seed or g_label != label:
                    continue
                centre = [statistics.fmean(p[k] for p in pts) for k in range(3)]
                if math.dist(centre, xyz) <= SAME_TARGET_MM:
                    pts.append(xyz)
                    found = name
                    break
            if found is None:
                counters[seed] = counters.get(seed, 0) + 1
                found = (f"p{seed}/" if seed is not None else "") + f"T{counters[seed]}"
                groups.append((seed, label, [xyz], found))
            names[(d.spec.name, d.spec.index, r["lesion_label"])] = found
    return names


def target_order(name: str) -> tuple[int, int]:
    """Sort key of a target name (``T3``, ``p2/T1``): phantom seed, then number."""
    prefix, _, number = name.rpartition("T")
    return (int(prefix.strip("p/") or -1), int(number))


@dataclass
class _Target:
    phantom_seed: int | None
    true_label: int
    coords: list[list[float]] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    errors_mm: list[float] = field(default_factory=list)
    times_s: list[float] = field(default_factory=list)
    needles: int = 0
    hits: int = 0
    successes: int = 0


def _attempt_targets(data: AttemptData, targets: dict[str, _Target],
                     names: dict[tuple[str, int, int], str]) -> None:
    """Add one attempt's needles to the per-target rows (named by :func:`identify_targets`)."""
    report = data.report or {}
    duration = {i["plan"]["lesion_label"]: i["duration_s"]
                for i in report.get("insertions") or []}
    truth = report.get("truth") or {}
    success = {t["lesion_label"]: bool(t["success"]) for t in truth.get("targets") or []}
    for r, label in needles_of(data):
        name = names[(data.spec.name, data.spec.index, r["lesion_label"])]
        t = targets.setdefault(name, _Target(data.spec.phantom_seed, label))
        t.needles += 1
        t.seeds.append(data.spec.seed)
        t.coords.append([1e3 * c for c in r["target_true"]])
        if r.get("error_m") is not None:
            t.errors_mm.append(1e3 * r["error_m"])
        t.hits += bool(r.get("hit"))
        t.successes += success.get(r["lesion_label"], False)
        if r["lesion_label"] in duration:
            t.times_s.append(duration[r["lesion_label"]])


def summarise_profile(name: str, attempts: list[AttemptData],
                      names: dict[tuple[str, int, int], str] | None = None) -> dict[str, Any]:
    """The ``summary.json`` entry of one profile (its attempts in attempt order); ``names``
    from :func:`identify_targets` over every profile (default: over these attempts)."""
    ended = [a for a in attempts if a.outcome is not None]
    failed = [a for a in ended if a.outcome is not None and a.outcome["status"] in FAILED]
    reports = [a.report for a in ended if a.report is not None]
    errors = [1e3 * r["error_m"] for rep in reports for r in truth_results(rep)
              if r.get("error_m") is not None]
    times = [i["duration_s"] for rep in reports for i in rep.get("insertions") or []]
    truths = [rep["truth"] for rep in reports if rep.get("truth")]
    frames = sum(rep.get("frames", 0) for rep in reports)
    in_contact = sum(rep.get("frames_in_contact", 0) for rep in reports)
    contacts = [rep["contact"] for rep in reports if rep.get("contact")]
    weights = [max(c.get("scan_time_s", 0.0), 0.0) for c in contacts]
    if contacts and sum(weights) <= 0:
        weights = [1.0] * len(contacts)
    wsum = sum(weights)
    force_mean = force_sd = path_out = force_max = None
    if contacts:
        m = sum(w * c["force_mean_n"] for w, c in zip(weights, contacts, strict=True)) / wsum
        second = sum(w * (c["force_sd_n"] ** 2 + c["force_mean_n"] ** 2)
                     for w, c in zip(weights, contacts, strict=True)) / wsum
        force_mean, force_sd = round(m, 4), round(math.sqrt(max(second - m * m, 0.0)), 4)
        force_max = round(max(c["force_max_n"] for c in contacts), 4)
        path_out = round(100.0 * sum(w * c["path_out_of_contact"]
                                     for w, c in zip(weights, contacts, strict=True)) / wsum, 4)
    if names is None:
        names = identify_targets(attempts)
    targets: dict[str, _Target] = {}
    for a in ended:
        _attempt_targets(a, targets, names)
    per_target = []
    for key in sorted(targets, key=target_order):
        t = targets[key]
        coords = [round(statistics.fmean(c[k] for c in t.coords), 2) for k in range(3)]
        per_target.append({
            "target": key, "phantom_seed": t.phantom_seed, "true_label": t.true_label,
            "seeds": sorted(set(t.seeds)), "coordinates_mm": coords, "needles": t.needles,
            "measured": len(t.errors_mm), "hits": t.hits, "successes": t.successes,
            "mean_error_mm": _mean(t.errors_mm), "sd_error_mm": _sd(t.errors_mm),
            "mean_time_s": _mean(t.times_s)})
    return {
        "profile": name,
        "attempts": len(attempts),
        "attempts_ended": len(ended),
        "attempts_failed": len(failed),
        "attempts_not_run": len(attempts) - len(ended),
        "targets_attempted": sum(len(truth_results(rep)) for rep in reports),
        "true_targets": sum(t.get("matched", 0) + t.get("missed", 0) for t in truths),
        "successes": sum(t.get("successes", 0) for t in truths),
        "hits": sum(bool(r.get("hit")) for rep in reports for r in truth_results(rep)),
        "false_lesions": sum(t.get("false_lesions", 0) for t in truths),
        "missed": sum(t.get("missed", 0) for t in truths),
        "mean_error_mm": _mean(errors),
        "sd_error_mm": _sd(errors),
        "median_error_mm": round(statistics.median(errors), 4) if errors else None,
        "mean_time_s": _mean(times),
        "sd_time_s": _sd(times),
        "frames": frames,
        "out_of_contact_pct": round(100.0 * (frames - in_contact) / frames, 4) if frames
        else None,
        "path_out_of_contact_pct": path_out,
        "force_mean_n": force_mean,
        "force_sd_n": force_sd,
        "force_max_n": force_max,
        "failed": [{"attempt": a.spec.index, "status": a.outcome["status"],
                    "failed_step": a.outcome.get("failed_step"),
                    "error_type": a.outcome.get("error_type"),
                    "error": a.outcome.get("error")}
                   for a in failed if a.outcome is not None],
        "per_target": per_target,
    }


def summarise(plan: list[AttemptSpec], data: list[AttemptData], phantoms: int | None,
              sets: tuple[str, ...] = ()) -> dict[str, Any]:
    """The whole ``summary.json``: the comparison's parameters and one entry per profile, in
    the order the profiles were given."""
    names = list(dict.fromkeys(s.name for s in plan))
    by_name: dict[str, list[AttemptData]] = {n: [] for n in names}
    for d in sorted(data, key=lambda d: d.spec.index):
        by_name[d.spec.name].append(d)
    seeds = sorted({s.seed for s in plan})
    targets = identify_targets(data)
    return {
        "schema_version": SUMMARY_SCHEMA,
        "attempts": len(seeds),
        "seeds": seeds,
        "phantoms": phantoms,
        "sets": list(sets),
        "profiles": [summarise_profile(n, by_name[n], targets) for n in names],
    }


# --- text outputs --------------------------------------------------------------------------
def first_line(text: str | None, limit: int) -> str:
    """The first line of ``text`` (empty for None or blank), at most ``limit`` characters."""
    lines = (text or "").strip().splitlines()
    return lines[0][:limit] if lines else ""


def _num(v: float | None, spec: str = ".2f") -> str:
    return "–" if v is None else format(v, spec)


def _pm(mean: float | None, sd: float | None) -> str:
    if mean is None:
        return "–"
    return f"{mean:.2f}" + ("" if sd is None else f" ± {sd:.2f}")


def table_md(summary: dict[str, Any]) -> str:
    """``table.md``: per target and mode the coordinates, mean error and mean time, overall
    per mode (like the paper's Table I), then successes, attempts and contact per mode."""
    profiles = summary["profiles"]
    names = [p["profile"] for p in profiles]
    keys: dict[str, list[list[float]]] = {}
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    for p in profiles:
        for t in p["per_target"]:
            keys.setdefault(t["target"], []).append(t["coordinates_mm"])
            rows.setdefault(t["target"], {})[p["profile"]] = t
    phantoms = summary.get("phantoms")
    what = (f"{summary['attempts']} attempts per mode (run seeds "
            f"{summary['seeds'][0]}–{summary['seeds'][-1]})"
            + (f" on {phantoms} randomised phantoms" if phantoms else ""))
    if any(p["attempts_not_run"] for p in profiles):
        what += "; ended so far: " + ", ".join(f"{p['profile']} {p['attempts_ended']}"
                                               for p in profiles)
    lines = [f"# Comparison: {' vs '.join(names)}", "", what + ".", "",
             "Targeting error: distance from the true target centre to the needle line "
             "(ground truth), mean ± SD over the needles; time: per target on the arm's clock.",
             ""]
    head = ["Target", "Coordinates x, y, z (mm)"]
    for n in names:
        head += [f"{n}: error (mm)", f"{n}: time (s)"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    for key in sorted(keys, key=target_order):
        xyz = [statistics.fmean(c[i] for c in keys[key]) for i in range(3)]
        cells = [key, ", ".join(f"{v:.1f}" for v in xyz)]
        for n in names:
            t = rows[key].get(n)
            cells += ["–", "–"] if t is None else [_pm(t["mean_error_mm"], t["sd_error_mm"]),
                                                   _num(t["mean_time_s"], ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    cells = ["**Overall**", ""]
    for p in profiles:
        cells += [f"**{_pm(p['mean_error_mm'], p['sd_error_mm'])}**",
                  f"**{_num(p['mean_time_s'], '.1f')}**"]
    lines += ["| " + " | ".join(cells) + " |", ""]
    lines += ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]

    def row(label: str, fn: Any) -> None:
        lines.append(f"| {label} | " + " | ".join(fn(p) for p in profiles) + " |")

    row("successes / true targets", lambda p: f"{p['successes']}/{p['true_targets']}")
    row("needles inserted (hits)", lambda p: f"{p['targets_attempted']} ({p['hits']})")
    row("attempts ended / failed / not run",
        lambda p: f"{p['attempts_ended']} / {p['attempts_failed']} / {p['attempts_not_run']}")
    row("false lesions / missed lesions", lambda p: f"{p['false_lesions']} / {p['missed']}")
    row("scan frames out of contact (%)", lambda p: _num(p["out_of_contact_pct"], ".1f"))
    row("scan path out of contact (%)", lambda p: _num(p["path_out_of_contact_pct"], ".1f"))
    row("contact force mean ± SD (N)", lambda p: _pm(p["force_mean_n"], p["force_sd_n"]))
    row("contact force max (N)", lambda p: _num(p["force_max_n"], ".1f"))
    failed = [(p["profile"], f) for p in profiles for f in p["failed"]]
    if failed:
        lines += ["", "Failed attempts:", ""]
        for name, f in failed:
            where = f" in {f['failed_step']}" if f["failed_step"] else ""
            lines.append(f"- {name} attempt {f['attempt']}: {f['status']}{where}: "
                         f"{f['error_type']}: {first_line(f['error'], 160)}")
    return "\n".join(lines) + "\n"


ATTEMPT_COLUMNS = ["profile", "attempt", "seed", "phantom_seed", "status", "failed_step",
                   "error_type", "error", "lesions_found", "needles", "hits", "successes",
                   "mean_error_mm", "mean_time_s", "frames", "frames_out_of_contact_pct",
                   "force_mean_n", "force_sd_n", "wall_s", "host"]


def attempts_csv(data: list[AttemptData]) -> str:
    """``attempts.csv``: one row per attempt (profile order, then attempt), including those
    not run yet (status ``not_run``)."""
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(ATTEMPT_COLUMNS)
    for d in data:
        o = d.outcome or {}
        rep = d.report if d.outcome is not None and d.report is not None else {}
        res = truth_results(rep) if rep else []
        errs = [1e3 * r["error_m"] for r in res if r.get("error_m") is not None]
        times = [i["duration_s"] for i in rep.get("insertions") or []]
        contact = rep.get("contact") or {}
        frames = rep.get("frames", 0)
        truth = rep.get("truth") or {}
        out.writerow([
            d.spec.name, d.spec.index, d.spec.seed,
            "" if d.spec.phantom_seed is None else d.spec.phantom_seed,
            o.get("status", "not_run"), o.get("failed_step") or "", o.get("error_type") or "",
            first_line(o.get("error"), 200),
            len(rep.get("lesions") or []), len(res), sum(bool(r.get("hit")) for r in res),
            truth.get("successes", ""), _num(_mean(errs), ".3f") if errs else "",
            _num(_mean(times), ".2f") if times else "", frames,
            f"{100.0 * (frames - rep.get('frames_in_contact', 0)) / frames:.2f}" if frames else "",
            _num(contact.get("force_mean_n"), ".3f") if contact else "",
            _num(contact.get("force_sd_n"), ".3f") if contact else "",
            f"{o['wall_s']:.2f}" if "wall_s" in o else "", o.get("host", ""),
        ])
    return buf.getvalue()
