"""The whole simulated procedure with a NIfTI atlas vs the generated one, per seed.

Issue 13's done-when: "a profile with a NIfTI atlas runs the whole simulated procedure with the
same registration accuracy as the generated atlas". For each seed, the simulated world of
``PROFILE`` (default ``profiles/sim-impedance.yaml``) writes its generic CT atlas as a
TotalSegmentator-like folder (``hardware/sim/phantom/ct_export.py``: body and liver masks on
2.5 × 3 × 3.5 mm voxels with a rotated, LPS-stored affine in RAS, the landmarks as a Slicer
``.mrk.json``); then the procedure runs twice with that seed, with ``workflow.atlas: world``
(the generated atlas) and with ``workflow.atlas: <the folder>`` (read by
``framework/nifti_atlas.py``). Printed and kept per run: the ground-truth liver centroid error
(total, in-plane, depth), the registration's fitness and scale, the lesions found and the
targeting errors; and per seed the difference of the two liver centroid errors.

The exit status is 1 when a run does not complete or when the NIfTI atlas's liver centroid
error is more than one voxel edge (3.5 mm) from the generated atlas's on any seed.

Resumable: each run's figures go to ``OUT/seed<S>_<world|nifti>.json`` as it ends; a rerun
skips those that exist.

Run:  nice -n 10 .venv/bin/python benchmarks/nifti_atlas.py [--seeds 0 1 2]
      [--out benchmarks/results/nifti_atlas] [--profile profiles/sim-impedance.yaml]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import finish  # noqa: E402

#: The largest voxel edge of the written atlas, m: the two atlases must agree to this.
VOXEL_M = 3.5e-3


def write_atlas(profile: str, seed: int, folder: Path) -> Path:
    """The CT folder of ``profile``'s simulated world for ``seed``."""
    from autobiopsy.hardware.sim.phantom.ct_export import write_ct_atlas
    from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
    from autobiopsy.profiles import load_profile

    prof = load_profile(ROOT / profile)
    with SimWorld(WorldConfig(**prof.world.params), seed=seed) as world:
        return write_ct_atlas(world, folder)


def run(profile: str, seed: int, atlas: str, stop_after: str | None = None) -> dict[str, Any]:
    """The whole procedure of ``profile`` with ``seed`` and ``workflow.atlas: atlas`` (up to
    ``stop_after`` when given)."""
    from autobiopsy.engine import Engine
    from autobiopsy.profiles import load_profile

    prof = load_profile(ROOT / profile, overrides=[f"workflow.atlas={atlas}"])
    workflow = prof.workflow.model_copy(update={"save_frames": "none", "volume_voxel_mm": 0,
                                                "stop_after": stop_after})
    prof = prof.model_copy(update={"seed": seed, "workflow": workflow})
    with tempfile.TemporaryDirectory() as tmp:
        c0 = time.process_time()
        report = Engine(prof, out_dir=Path(tmp) / "run").run()
        cpu = time.process_time() - c0
    truth = report.truth
    reg = report.registration
    liver = _liver_errors(profile, seed, atlas, reg) if truth is None else (
        truth.liver_centroid_error_m, truth.liver_centroid_error_inplane_m,
        truth.liver_centroid_error_depth_m)
    results = [r for r in report.results if r.method == "ground-truth"]

    def mm(v: float | None) -> float | None:
        return None if v is None else round(1e3 * v, 3)

    return {
        "seed": seed, "atlas": atlas, "status": report.status, "error": report.error,
        "liver_centroid_error_mm": mm(liver[0]),
        "liver_inplane_mm": mm(liver[1]), "liver_depth_mm": mm(liver[2]),
        "fitness": None if reg is None else round(reg.fitness, 4),
        "scale": None if reg is None else round(reg.scale, 5),
        "lesions_found": len(report.lesions),
        "successes": None if truth is None else truth.successes,
        "targets": len(results), "hits": sum(r.hit for r in results),
        "errors_mm": [mm(r.error_m) for r in results],
        "cpu_s": round(cpu, 1),
    }


def _liver_errors(profile: str, seed: int, atlas: str, registration: Any
                  ) -> tuple[float | None, float | None, float | None]:
    """The liver centroid error (total, in the table plane, in depth; m) of ``registration``
    with ``atlas``, as the ground-truth evaluator's assessment computes it, for a run that
    ended before the assessment (``--tiny``)."""
    from autobiopsy.hardware.sim.world import SimWorld, WorldConfig
    from autobiopsy.nifti_atlas import load_nifti_atlas
    from autobiopsy.plugins.evaluation.ground_truth import liver_centroid_offset
    from autobiopsy.profiles import load_profile

    if registration is None:
        return None, None, None
    prof = load_profile(ROOT / profile)
    with SimWorld(WorldConfig(**prof.world.params), seed=seed) as world:
        model = world.atlas() if atlas == "world" else load_nifti_atlas(Path(atlas))
        truth = world.organ_truth("liver")
        assert truth is not None
        d = liver_centroid_offset(registration, model, truth)
    return (float(math.hypot(*d)), float(math.hypot(d[0], d[1])), abs(float(d[2])))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--profile", default="profiles/sim-impedance.yaml")
    ap.add_argument("--out", type=Path, default=None,
                    help="default benchmarks/results/nifti_atlas (a temporary folder with --tiny)")
    ap.add_argument("--tiny", action="store_true",
                    help="seed 0 only, each run up to the registration")
    ap.add_argument("--json", type=Path, default=None, help="the summary, also as OUT/summary.json")
    args = ap.parse_args(argv)
    stop_after = "registration" if args.tiny else None
    if args.tiny:
        args.seeds = [0]
    with tempfile.TemporaryDirectory() as scratch:
        out = args.out or (Path(scratch) if args.tiny
                           else ROOT / "benchmarks/results/nifti_atlas")
        return _main(args, out, stop_after)


def _main(args: argparse.Namespace, out: Path, stop_after: str | None) -> int:
    out.mkdir(parents=True, exist_ok=True)
    done = "partial" if stop_after else "completed"
    rows: dict[tuple[int, str], dict[str, Any]] = {}
    for seed in args.seeds:
        for kind in ("world", "nifti"):
            path = out / f"seed{seed}_{kind}.json"
            if not path.exists():
                if kind == "world":
                    row = run(args.profile, seed, "world", stop_after)
                else:
                    with tempfile.TemporaryDirectory() as tmp:
                        folder = write_atlas(args.profile, seed, Path(tmp) / "patient-ct")
                        row = run(args.profile, seed, str(folder), stop_after)
                    row["atlas"] = "nifti"
                path.write_text(json.dumps(row, indent=2, allow_nan=False))
            rows[(seed, kind)] = json.loads(path.read_text())

    failures: list[str] = []
    print(f"{'seed':>4} {'atlas':<6}{'status':<11}{'liver mm':>9}{'in-plane':>9}{'depth':>7}"
          f"{'fitness':>9}{'scale':>8}{'hits':>6}  errors mm")
    per_seed = []
    for seed in args.seeds:
        for kind in ("world", "nifti"):
            r = rows[(seed, kind)]
            print(f"{seed:>4} {kind:<6}{r['status']:<11}{r['liver_centroid_error_mm'] or 0:>9.2f}"
                  f"{r['liver_inplane_mm'] or 0:>9.2f}{r['liver_depth_mm'] or 0:>7.2f}"
                  f"{r['fitness'] or 0:>9.3f}{r['scale'] or 0:>8.4f}"
                  f"{r['hits']:>3}/{r['targets']:<2}  {r['errors_mm']}")
            if r["status"] != done or r["error"]:
                failures.append(f"seed {seed}, {kind} atlas: {r['status']} ({r['error']})")
        a, b = rows[(seed, "world")], rows[(seed, "nifti")]
        if a["liver_centroid_error_mm"] is not None and b["liver_centroid_error_mm"] is not None:
            gap = abs(a["liver_centroid_error_mm"] - b["liver_centroid_error_mm"])
            per_seed.append({"seed": seed, "liver_error_gap_mm": round(gap, 3)})
            if gap > 1e3 * VOXEL_M:
                failures.append(f"seed {seed}: liver centroid error {b['liver_centroid_error_mm']}"
                                f" mm with NIfTI vs {a['liver_centroid_error_mm']} mm generated")
    summary = {"benchmark": "nifti_atlas", "profile": args.profile, "tiny": args.tiny,
               "runs": [rows[(s, k)] for s in args.seeds for k in ("world", "nifti")],
               "per_seed": per_seed,
               "failures": failures}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    return finish(summary, failures, args.json)


if __name__ == "__main__":
    sys.exit(main())
