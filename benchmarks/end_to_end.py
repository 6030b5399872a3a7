"""End to end: the whole procedure on the simulated rig, per profile and seed.

For each profile and seed, ``autobiopsy.run`` performs the paper's workflow (camera capture,
ATIR, multi-sweep scan, CHT + CIR, DBSCAN, needle planning and insertion) and the
ground-truth evaluator measures the targeting error (distance from the true target centre to
the true needle line). Per profile it prints: lesions found vs true ones, targeted lesions,
hits (needle line within the lesion radius), targeting error mean ± SD and median, robot time
per target (simulated seconds from needle plan to retraction, the paper's "mean time"), and
wall time per run with its ratio against the first profile (the baseline, same process).

Run:  .venv/bin/python benchmarks/end_to_end.py [--profiles A.yaml B.yaml] [--seeds 3]
      [--json out.json] [--tiny]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PROFILES = ["profiles/sim-perfect.yaml", "profiles/sim-position.yaml",
                    "profiles/sim-impedance.yaml"]


def run_one(profile_path: str, seed: int, stop_after: str | None) -> dict[str, Any]:
    """Run one profile with one seed; return the figures of its report."""
    from autobiopsy.engine import Engine
    from autobiopsy.profiles import load_profile

    prof = load_profile(ROOT / profile_path)
    workflow = prof.workflow.model_copy(update={"stop_after": stop_after,
                                                "save_frames": "none", "volume_voxel_mm": 0})
    prof = prof.model_copy(update={"seed": seed, "workflow": workflow})
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        report = Engine(prof, out_dir=Path(tmp) / "run").run()
        wall = time.perf_counter() - t0
    return {
        "profile": prof.name, "seed": seed, "status": report.status,
        "failed_step": report.failed_step, "error_type": report.error_type,
        "lesions_found": len(report.lesions),
        "targeted": len(report.results),
        "hits": sum(r.hit for r in report.results),
        "errors_mm": [1e3 * r.error_m for r in report.results],
        "target_times_s": [i.duration_s for i in report.insertions],
        "frames": report.frames, "frames_in_contact": report.frames_in_contact,
        "wall_s": wall,
    }


def summarise(rows: list[dict[str, Any]], baseline_wall: float) -> dict[str, Any]:
    """Pool the runs of one profile."""
    errs = [e for r in rows for e in r["errors_mm"]]
    times = [t for r in rows for t in r["target_times_s"]]
    walls = [r["wall_s"] for r in rows]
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
    }


def fmt(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profiles", nargs="+", default=DEFAULT_PROFILES)
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per profile")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--tiny", action="store_true",
                    help="one seed of the perfect profile, stopping after the scan plan")
    args = ap.parse_args(argv)
    profiles = ["profiles/sim-perfect.yaml"] if args.tiny else args.profiles
    seeds = [0] if args.tiny else list(range(args.seeds))
    stop_after = "scan_plan" if args.tiny else None

    rows = [run_one(p, s, stop_after) for p in profiles for s in seeds]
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
    for r in rows:
        if r["status"] == "failed":
            print(f"  {r['profile']} seed {r['seed']}: failed in {r['failed_step']} "
                  f"({r['error_type']})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": summary, "runs": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
