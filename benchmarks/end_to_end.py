"""End to end: the whole procedure on the simulated rig, per profile and seed.

For each profile and seed, ``autobiopsy.run`` performs the paper's workflow (camera capture,
ATIR, multi-sweep scan, CHT + CIR, DBSCAN, needle planning and insertion) and the
ground-truth evaluator measures the targeting error (distance from the true target centre to
the true needle line). Per profile it prints: lesions found vs true ones, targeted lesions,
hits (needle line within the lesion radius), targeting error mean ± SD and median, robot time
per target (simulated seconds from needle plan to retraction, the paper's "mean time"), and
wall time per run with its ratio against the first profile (the baseline, same process).

``--tiny`` is the whole procedure once on ``sim-perfect`` (seed 0) with a short scan: three
sweeps over a phantom with two targets (``SHORT_SCAN``, applied like ``autobiopsy run --set``).

Speed: per profile, the median wall and CPU time (user + system of this process, which runs
the engine; ``time.process_time``) of a whole run and of every workflow step (``build`` and
``connect`` included, the per-lesion sub-steps inside ``needles``). The machine's load average
is printed and kept in the JSON: on a shared machine the wall time grows with the load, the
CPU time much less. ``--baseline FILE`` (a JSON this script wrote before) prints each step's
medians against the baseline's for the same profile, with the ratios (now / baseline).

The exit status is 1 when a run inside did not complete (its report's status is not
``completed``, or ``partial`` with ``--stop-after``); the failing runs are listed on stderr.

Run:  .venv/bin/python benchmarks/end_to_end.py [--profiles A.yaml B.yaml] [--seeds 3]
      [--set dotted.key=VALUE ...] [--stop-after STEP] [--json out.json] [--tiny]
      [--baseline benchmarks/baselines/FILE.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PROFILES = ["profiles/sim-perfect.yaml", "profiles/sim-position.yaml",
                    "profiles/sim-impedance.yaml"]
SHORT_SCAN = ["stages.planner.params.sweeps=3", "world.params.phantom.lesion_count=2"]


def run_one(profile_path: str, seed: int, stop_after: str | None,
            overrides: list[str] | None = None) -> dict[str, Any]:
    """Run one profile with one seed (and ``dotted.key=VALUE`` overrides); return the figures
    of its report."""
    from autobiopsy.engine import Engine
    from autobiopsy.profiles import load_profile

    prof = load_profile(ROOT / profile_path, overrides=overrides or [])
    workflow = prof.workflow.model_copy(update={"stop_after": stop_after,
                                                "save_frames": "none", "volume_voxel_mm": 0})
    prof = prof.model_copy(update={"seed": seed, "workflow": workflow})
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        report = Engine(prof, out_dir=Path(tmp) / "run").run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    # top-level steps only: the per-lesion sub-steps (needle[k].…) run inside "needles"
    steps = {r.step: {"wall_s": r.wall_s, "cpu_s": r.cpu_s, "device_s": r.device_s}
             for r in report.steps if "[" not in r.step}
    # One result per insertion and evaluator: the targeting figures are the ground truth's
    # (all results when no evaluator reads it), the image-based evaluator's beside them.
    truth = [r for r in report.results if r.method == "ground-truth"] or list(report.results)
    seen = [r for r in report.results if r.needle_visible is not None]
    return {
        "profile": prof.name, "seed": seed, "status": report.status,
        "failed_step": report.failed_step, "error_type": report.error_type,
        "error": report.error,
        "lesions_found": len(report.lesions),
        "targeted": len(truth),
        "hits": sum(r.hit for r in truth),
        "errors_mm": [1e3 * r.error_m for r in truth if r.error_m is not None],
        "targets": [{"true_label": r.true_label, "hit": r.hit,
                     "error_mm": None if r.error_m is None else 1e3 * r.error_m}
                    for r in truth],
        "us_needle_errors_mm": [1e3 * r.error_m for r in seen if r.error_m is not None],
        "needle_visible": sum(bool(r.needle_visible) for r in seen),
        "successes": None if report.truth is None else report.truth.successes,
        "false_lesions": None if report.truth is None else report.truth.false_lesions,
        "missed": None if report.truth is None else report.truth.missed,
        "target_times_s": [i.duration_s for i in report.insertions],
        "frames": report.frames, "frames_in_contact": report.frames_in_contact,
        "wall_s": wall, "cpu_s": cpu, "steps": steps,
    }


def summarise(rows: list[dict[str, Any]], baseline_wall: float) -> dict[str, Any]:
    """Pool the runs of one profile."""
    errs = [e for r in rows for e in r["errors_mm"]]
    times = [t for r in rows for t in r["target_times_s"]]
    walls = [r["wall_s"] for r in rows]
    cpus = [r["cpu_s"] for r in rows if r.get("cpu_s") is not None]
    names: list[str] = []
    for r in rows:
        names += [n for n in r.get("steps", {}) if n not in names]

    def step_median(name: str, key: str) -> float | None:
        vals = [r["steps"][name][key] for r in rows
                if name in r.get("steps", {}) and r["steps"][name].get(key) is not None]
        return statistics.median(vals) if vals else None

    return {
        "profile": rows[0]["profile"], "runs": len(rows),
        "completed": sum(r["status"] in ("completed", "partial") for r in rows),
        "lesions_found": sum(r["lesions_found"] for r in rows),
        "targeted": len(errs), "hits": sum(r["hits"] for r in rows),
        "error_mean_mm": statistics.fmean(errs) if errs else None,
        "error_sd_mm": statistics.stdev(errs) if len(errs) > 1 else None,
        "error_median_mm": statistics.median(errs) if errs else None,
        "time_per_target_s": statistics.median(times) if times else None,
        "contact_pct": 100.0 * sum(r["frames_in_contact"] for r in rows)
        / max(1, sum(r["frames"] for r in rows)),
        "wall_median_s": statistics.median(walls),
        "wall_ratio": statistics.median(walls) / baseline_wall if baseline_wall else None,
        "cpu_median_s": statistics.median(cpus) if cpus else None,
        "steps": {n: {"wall_median_s": step_median(n, "wall_s"),
                      "cpu_median_s": step_median(n, "cpu_s")} for n in names},
    }


def ratio(now: float | None, before: float | None) -> float | None:
    """``now / before``, or None when either is missing (or ``before`` is 0)."""
    return now / before if now is not None and before else None


def speed_table(summary: list[dict[str, Any]], baseline: dict[str, Any] | None) -> list[str]:
    """Lines of the per-step speed table: medians of wall and CPU time per step and whole run,
    and, with a baseline (a JSON this script wrote), its medians for the same profile and the
    ratios now / baseline."""
    before = {s["profile"]: s for s in (baseline or {}).get("summary", [])}
    lines = ["| profile | step | wall s | CPU s | baseline wall s | baseline CPU s "
             "| wall ratio | CPU ratio |", "|---|---|---|---|---|---|---|---|"]
    for s in summary:
        b = before.get(s["profile"], {})
        rows = [(n, v["wall_median_s"], v["cpu_median_s"],
                 b.get("steps", {}).get(n, {}).get("wall_median_s"),
                 b.get("steps", {}).get(n, {}).get("cpu_median_s"))
                for n, v in s.get("steps", {}).items()]
        rows.append(("(whole run)", s["wall_median_s"], s.get("cpu_median_s"),
                     b.get("wall_median_s"), b.get("cpu_median_s")))
        for name, wall, cpu, b_wall, b_cpu in rows:
            lines.append(f"| {s['profile']} | {name} | {fmt(wall)} | {fmt(cpu)} | {fmt(b_wall)} "
                         f"| {fmt(b_cpu)} | {fmt(ratio(wall, b_wall))} "
                         f"| {fmt(ratio(cpu, b_cpu))} |")
    return lines


def fmt(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profiles", nargs="+", default=DEFAULT_PROFILES)
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per profile")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="profile override, as `autobiopsy run --set`")
    ap.add_argument("--stop-after", default=None, help="end every run after this step")
    ap.add_argument("--tiny", action="store_true",
                    help="the perfect profile once (seed 0) with a short scan (SHORT_SCAN)")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="a JSON this script wrote: per-step times against it")
    args = ap.parse_args(argv)
    before = json.loads(args.baseline.read_text()) if args.baseline else None
    profiles = ["profiles/sim-perfect.yaml"] if args.tiny else args.profiles
    seeds = [0] if args.tiny else list(range(args.seeds))
    overrides = [*SHORT_SCAN, *args.overrides] if args.tiny else args.overrides

    load_before = os.getloadavg()
    rows = [run_one(p, s, args.stop_after, overrides) for p in profiles for s in seeds]
    load_after = os.getloadavg()
    by_profile: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_profile.setdefault(r["profile"], []).append(r)
    first = next(iter(by_profile.values()))
    baseline = statistics.median(r["wall_s"] for r in first)
    summary = [summarise(v, baseline) for v in by_profile.values()]

    print(f"end to end: {len(seeds)} seed(s) per profile; baseline {summary[0]['profile']}")
    print("| profile | runs ok | lesions found | targeted | hits | error mm mean ± SD "
          "| median | robot s / target | frames in contact % | wall s | wall / baseline |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for s in summary:
        print(f"| {s['profile']} | {s['completed']}/{s['runs']} | {s['lesions_found']} "
              f"| {s['targeted']} | {s['hits']} | {fmt(s['error_mean_mm'])} ± "
              f"{fmt(s['error_sd_mm'])} | {fmt(s['error_median_mm'])} "
              f"| {fmt(s['time_per_target_s'], '.1f')} | {fmt(s['contact_pct'], '.0f')} "
              f"| {fmt(s['wall_median_s'], '.1f')} | {fmt(s['wall_ratio'])} |")
    print(f"\nspeed per step (medians; load average {load_before[0]:.1f} before, "
          f"{load_after[0]:.1f} after, on {os.cpu_count()} CPUs"
          + (f"; baseline {args.baseline}" if args.baseline else "") + ")")
    print("\n".join(speed_table(summary, before)))
    expected = "partial" if args.stop_after else "completed"
    bad = [r for r in rows if r["status"] != expected]
    for r in bad:
        print(f"{r['profile']} seed {r['seed']}: {r['status']}, not {expected}"
              + (f" (failed in {r['failed_step']}: {r['error_type']}: {r['error']})"
                 if r["failed_step"] else ""), file=sys.stderr)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": summary, "runs": rows, "overrides": overrides,
                                         "stop_after": args.stop_after,
                                         "load_average": [load_before[0], load_after[0]],
                                         "cpus": os.cpu_count()}, indent=2))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
