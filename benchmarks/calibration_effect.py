"""With and without calibration, end to end: per seed, every calibration kind on that seed's
simulated rig, then the whole procedure with and without the calibration file.

For each seed: the four calibrations (hand-eye, probe, guide, time-offset) run on
``profiles/sim-calibration.yaml`` with that seed (the same injected calibration errors, guide
offset and latency as ``profiles/sim-impedance.yaml`` with that seed: the error model draws
them from the seed alone) and go into one calibration file per seed; then ``end_to_end.run_one``
runs ``profiles/sim-impedance.yaml`` with that seed twice, without and with
``calibration: FILE``. The calibrations' errors against the injected truth (read from the
simulated world built for the seed) are kept beside the targeting errors.

Per-kind settings, as docs/calibration.md says the lab does it: the guide is swept in the
profile's water bath (``hardware/sim/water_bath.py``: the default error model, the needle does
not bend in water); the time offset sways the probe over a bead under the flat middle of the
mannequin (``TimeOffsetConfig.target_m``).

Resumable: each seed's calibration file keeps the kinds done, and each procedure run is
written to ``OUT/procedure/seed<S>_<with|without>.json`` as it ends; a rerun skips what exists.
``OUT/summary.json`` and the printed table are made from whatever is there.

Run:  nice -n 10 .venv/bin/python benchmarks/calibration_effect.py [--seeds 0 1 2] [--tiny]
      [--out benchmarks/results/calibration_effect] [--report]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from end_to_end import run_one  # noqa: E402

CAL_PROFILE = "profiles/sim-calibration.yaml"
RUN_PROFILE = "profiles/sim-impedance.yaml"
KINDS = ["time-offset", "hand-eye", "probe", "guide"]


def kind_overrides(kind: str) -> list[str]:
    """The ``--set`` overrides of one calibration kind on ``CAL_PROFILE`` (module docstring)."""
    if kind == "time-offset":
        from autobiopsy.plugins.calibration.time_offset import TimeOffsetConfig

        target = list(TimeOffsetConfig().target_m)
        return [f"world.params.calibration.beads=[{{position_m: {target}}}]"]
    return []


def truth(seed: int) -> dict[str, Any]:
    """The injected errors of ``RUN_PROFILE`` with ``seed``: true ``T_E^C``, ``T_E^U`` (4 × 4,
    metres), guide offset (rad), latency (s), and the nominal transforms."""
    from autobiopsy.components import default_registry
    from autobiopsy.engine.rig import build_rig
    from autobiopsy.profiles import load_profile

    registry = default_registry()
    prof = load_profile(ROOT / RUN_PROFILE, registry, overrides=[f"seed={seed}"])
    rig = build_rig(prof, registry)
    try:
        world = rig.world
        nominal = world.tool
        return {"T_E_C": world.tool_true.T_E_C.matrix.tolist(),
                "T_E_U": world.tool_true.T_E_U.matrix.tolist(),
                "T_E_C_nominal": nominal.T_E_C.matrix.tolist(),
                "T_E_U_nominal": nominal.T_E_U.matrix.tolist(),
                "guide_offset_rad": float(world.needle.angle_offset_rad),
                "latency_s": float(world.errors.ultrasound.latency_s)}
    finally:
        rig.close()


def transform_error(est: Any, true: Any) -> tuple[float, float]:
    """(translation mm, rotation deg) between two 4 × 4 transforms."""
    a, b = np.asarray(est, float), np.asarray(true, float)
    dt = 1e3 * float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    c = (float(np.trace(a[:3, :3].T @ b[:3, :3])) - 1.0) / 2.0
    return dt, math.degrees(math.acos(max(-1.0, min(1.0, c))))


def calibrate_seed(seed: int, cal_file: Path, log: logging.Logger) -> dict[str, float]:
    """Run every kind not yet in ``cal_file`` on ``CAL_PROFILE`` with ``seed``; returns the
    CPU seconds of those run now."""
    from autobiopsy.calibration import file as calfile
    from autobiopsy.calibration.run import calibrate
    from autobiopsy.profiles import load_profile

    cpu: dict[str, float] = {}
    for kind in KINDS:
        done = calfile.read(cal_file).results if cal_file.exists() else {}
        if kind in done:
            continue
        prof = load_profile(ROOT / CAL_PROFILE,
                            overrides=[f"seed={seed}", *kind_overrides(kind)])
        c0 = time.process_time()
        calibrate(prof, kind, cal_file)
        cpu[kind] = time.process_time() - c0
        log.info("seed %d: %s done in %.0f s CPU", seed, kind, cpu[kind])
    return cpu


def accuracy(cal_file: Path, true: dict[str, Any]) -> dict[str, Any]:
    """The calibration file's results against the truth, and the nominal values' errors."""
    from autobiopsy.calibration import file as calfile

    res = calfile.read(cal_file).results
    out: dict[str, Any] = {}
    for kind, key in (("hand-eye", "T_E_C"), ("probe", "T_E_U")):
        r = res.get(kind)
        est = None if r is None else getattr(r, key)
        if est is not None:
            matrix = est.matrix if hasattr(est, "matrix") else est
            out[kind] = dict(zip(("mm", "deg"), transform_error(matrix, true[key]),
                                 strict=True))
        out[f"{kind} nominal"] = dict(zip(("mm", "deg"),
                                          transform_error(true[f"{key}_nominal"], true[key]),
                                          strict=True))
    g = res.get("guide")
    if g is not None and g.guide is not None:
        out["guide"] = {"offset_deg": math.degrees(g.guide.offset_rad),
                        "true_deg": math.degrees(true["guide_offset_rad"]),
                        "error_deg": math.degrees(g.guide.offset_rad - true["guide_offset_rad"])}
    t = res.get("time-offset")
    if t is not None and t.time_offset_s is not None:
        out["time-offset"] = {"latency_ms": -1e3 * t.time_offset_s,
                              "true_ms": 1e3 * true["latency_s"],
                              "error_ms": -1e3 * t.time_offset_s - 1e3 * true["latency_s"]}
    return out


def fmt(v: float | None, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/calibration_effect")
    ap.add_argument("--report", action="store_true",
                    help="only the table and summary.json from the files already there")
    ap.add_argument("--json", type=Path, default=None, help="the summary, also written here")
    ap.add_argument("--tiny", action="store_true",
                    help="--report on the committed results of seeds 0-4, summary to --json only"
                         " (runs nothing; the calibrations themselves are tested in "
                         "tests/calibration)")
    args = ap.parse_args(argv)
    if args.tiny:
        args.report, args.seeds = True, [0, 1, 2, 3, 4]
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    log = logging.getLogger("calibration_effect")
    for noisy in ("autobiopsy",):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    out: Path = args.out
    if not args.tiny:
        (out / "procedure").mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    for seed in [] if args.report else args.seeds:
        truth_path = out / f"truth_seed{seed}.json"
        if not truth_path.exists():
            truth_path.write_text(json.dumps(truth(seed), indent=2))
        cal_file = out / f"calibration_seed{seed}.yaml"
        calibrate_seed(seed, cal_file, log)
        for label, overrides in (("without", []), ("with", [f"calibration={cal_file}"])):
            path = out / "procedure" / f"seed{seed}_{label}.json"
            if path.exists():
                continue
            row = run_one(RUN_PROFILE, seed, None, overrides)
            row["commit"], row["load_average"] = commit, os.getloadavg()[0]
            path.write_text(json.dumps(row, indent=2))
            log.info("seed %d %s: %s, errors %s mm", seed, label, row["status"],
                     [round(e, 2) for e in row["errors_mm"]])

    rows, lines = [], []
    lines.append("| seed | true lesion | error mm without | error mm with | hit without "
                 "| hit with |")
    lines.append("|---|---|---|---|---|---|")
    pooled: dict[str, list[float]] = {"without": [], "with": []}
    for seed in args.seeds:
        runs = {}
        for label in ("without", "with"):
            p = out / "procedure" / f"seed{seed}_{label}.json"
            if p.exists():
                runs[label] = json.loads(p.read_text())
        truth_path = out / f"truth_seed{seed}.json"
        cal_file = out / f"calibration_seed{seed}.yaml"
        acc = (accuracy(cal_file, json.loads(truth_path.read_text()))
               if truth_path.exists() and cal_file.exists() else {})
        rows.append({"seed": seed, "accuracy": acc,
                     **{label: {k: r.get(k) for k in ("status", "targets", "errors_mm", "hits",
                                                        "targeted", "lesions_found",
                                                        "commit", "cpu_s")}
                        for label, r in runs.items()}})
        by_label: dict[Any, dict[str, dict[str, Any]]] = {}
        for label, r in runs.items():
            for t in r.get("targets", []):
                by_label.setdefault(t["true_label"], {})[label] = t
            pooled[label] += r["errors_mm"]
        for lesion, pair in sorted(by_label.items(), key=lambda kv: str(kv[0])):
            w, c = pair.get("without", {}), pair.get("with", {})
            lines.append(f"| {seed} | {lesion} | {fmt(w.get('error_mm'))} "
                         f"| {fmt(c.get('error_mm'))} | {w.get('hit', '-')} "
                         f"| {c.get('hit', '-')} |")
    for label, errs in pooled.items():
        if errs:
            lines.append(f"| all | {label}: {len(errs)} targets | mean "
                         f"{statistics.fmean(errs):.2f} ± "
                         f"{statistics.stdev(errs) if len(errs) > 1 else 0.0:.2f} "
                         f"| median {statistics.median(errs):.2f} | | |")
    print("\n".join(lines))
    for r in rows:
        print(f"seed {r['seed']}: {json.dumps(r['accuracy'])}")
    summary = {"commit": commit, "seeds": args.seeds, "rows": rows, "pooled": pooled}
    if not args.tiny:
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps({**summary, "tiny": args.tiny}, indent=2,
                                        allow_nan=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
