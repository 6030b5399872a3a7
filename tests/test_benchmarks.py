"""Each benchmark runs once on its tiny setting, and the figures in its JSON are checked (row
counts, ranges, the perfect model's error), so none of them rots or silently measures nothing.

Only deterministic figures are held to bounds: the simulation is bit-identical for a seed, so
forces, errors and counts are exact; wall times drift with the machine's load and are checked
only for being measured (positive, finite). Each benchmark also exits non-zero when a run
inside it fails (checked in-process, by making one run fail).
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (ROOT / "benchmarks").glob("*.py") if not p.name.startswith("_"))


def measured(x: Any) -> bool:
    """A wall-time figure that was taken: a finite positive number."""
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


def check_contact(rows: list[dict[str, Any]]) -> None:
    # --tiny: a 40 mm sweep at ±4 mm, seed 0, one row per controller.
    assert [(r["controller"], r["surface_error_mm"]) for r in rows] == [
        ("position", 4.0), ("impedance", 4.0)]
    for r in rows:
        assert r["seeds"] == [0] and len(r["runs"]) == 1
        assert r["completed_pct"] == 100.0 and r["aborted_runs"] == 0
        assert r["runs"][0]["touchdown_in_contact"]
        assert 0.0 <= r["force_min_n"] <= r["force_mean_n"] + 1e-9 <= r["force_max_n"] + 2e-9
        assert r["force_max_n"] < 12.0  # under the force limit (nothing aborted)
        for key in ("out_of_contact_pct", "out_of_contact_time_pct",
                    "frames_out_of_contact_pct"):
            assert 0.0 <= r[key] <= 100.0, key
        assert 3.0 < r["sim_s"] < 10.0  # 20 poses, 0.15-0.3 s each
        assert measured(r["wall_s"]) and measured(r["real_time_factor"])
    pos, imp = rows
    # Impedance holds its 5 N set-point and never leaves the skin; position control tracks the
    # plan exactly but loses contact where the plan is above the skin.
    assert abs(imp["force_mean_n"] - 5.0) < 0.3 and imp["force_sd_n"] < 0.5
    assert imp["out_of_contact_pct"] == 0.0 and imp["frames_out_of_contact_pct"] == 0.0
    assert 0.1 < imp["tracking_error_mm"] < 2.0
    assert pos["tracking_error_mm"] < 0.05
    assert pos["out_of_contact_pct"] > 10.0
    assert pos["wall_ratio_vs_position"] == 1.0


def check_detection(data: dict[str, Any]) -> None:
    # --tiny: 10 mm lesions, default noise, 6 frames per detector; one elevational scan.
    cells = data["cells"]
    assert [(c["size_mm"], c["noise"], c["detector"]) for c in cells] == [
        (10.0, "default", "hough"), (10.0, "default", "cht-cir")]
    for c in cells:
        assert c["frames"] == 6
        assert c["lesions"] == c["tp"] + c["fn"] == 6  # quotas: 2 frames each with 0, 1, 2
        assert 0.0 <= c["precision"] <= 1.0 and 0.0 <= c["recall"] <= 1.0
        assert c["centre_error_mm_mean"] < 2.0
        assert measured(c["ms_median"])
    hough, cir = cells
    assert cir["precision"] >= 0.8 and cir["recall"] >= 0.8
    assert hough["precision"] < 0.5  # the raw Hough circles: several false ones per frame
    assert cir["fp"] < hough["fp"]
    [scan] = data["scans"]
    assert (scan["size_mm"], scan["noise"], scan["lesions"]) == (10.0, "default", 1)
    assert scan["centroid_error_mm"] < 1.0
    # --tiny external part: the first 8 shipped PyMUST frames and 5 worst-case frames.
    ext = data["external"]
    assert ext["frames"] == 8
    assert [(sc["detector"], sc["polarity"]) for sc in ext["scores"]] == [
        ("hough", "hyperechoic"), ("hough", "hypoechoic"),
        ("cht-cir", "hyperechoic"), ("cht-cir", "hypoechoic")]
    for sc in ext["scores"]:
        assert sc["frames"] == 8 and sc["rows"]
        for row in sc["rows"]:
            assert row["size_mm"] in (5.0, 10.0, 15.0, 20.0) and row["lesions"] >= 1
            assert 0 <= row["tp"] <= row["lesions"]
            assert (row["contrast_db"] > 0) == (sc["polarity"] == "hyperechoic")
    by = {(sc["detector"], sc["polarity"]): sc for sc in ext["scores"]}
    cir, hough_ext = by[("cht-cir", "hyperechoic")]["big"], by[("hough", "hyperechoic")]["big"]
    assert cir["lesions"] == cir["tp"] + cir["fn"] >= 5
    assert cir["recall"] >= 0.6 and cir["precision"] >= 0.8
    assert hough_ext["precision"] < 0.5
    for t in ext["timing"].values():
        for part in ("external", "worst_case", "all", "cpu_external", "cpu_worst_case",
                     "cpu_all"):
            assert measured(t[part]["ms_median"])
            assert t[part]["ms_median"] <= t[part]["ms_p95"] <= t[part]["ms_max"]
    assert len(ext["criteria"]) == 4


def check_end_to_end(data: dict[str, Any]) -> None:
    # --tiny: the whole procedure on sim-perfect (seed 0), short scan over two targets.
    [run] = data["runs"]
    assert (run["profile"], run["seed"], run["status"]) == ("sim-perfect", 0, "completed")
    assert run["lesions_found"] == run["targeted"] == run["hits"] == 2
    assert len(run["errors_mm"]) == 2
    assert all(0.0 <= e < 1.0 for e in run["errors_mm"])  # perfect model: sub-millimetre
    assert run["frames"] > 50 and run["frames_in_contact"] == run["frames"]
    assert all(5.0 < t < 30.0 for t in run["target_times_s"])  # robot s from plan to retract
    [row] = data["summary"]
    assert (row["runs"], row["completed"], row["targeted"], row["hits"]) == (1, 1, 2, 2)
    assert row["error_median_mm"] < 1.0 and row["contact_pct"] == 100.0
    assert row["wall_ratio"] == 1.0 and measured(row["wall_median_s"])


def check_registration(data: dict[str, Any]) -> None:
    # --tiny: one perfect seed, one timed call per item.
    res = data["results"]
    timed = ["keypoints/color-markers", "registration/atir", "registration/open3d",
             "roi/skin_patch", "planner/multi-sweep", "needle/ings"]
    assert [k for k in res if not k.startswith("accuracy/")] == timed
    for key in timed:
        assert measured(res[key]["median_ms"]) and res[key]["p90_ms"] >= res[key]["median_ms"]
    assert [res[k]["n"] for k in timed] == [1, 1, 1, 1, 1, 3]  # one INGS plan per lesion
    assert res["registration/open3d"]["ratio_vs_open3d_icp"] == 1.0
    atir = res["accuracy/perfect/registration/atir"]
    o3d = res["accuracy/perfect/registration/open3d"]
    assert atir["seeds"] == o3d["seeds"] == 1
    # The perfect model: the anchored ICP puts the liver within 0.5 mm in-plane; both
    # solvers lift it by the atlas's thinner body (~7 mm in depth, docs/results.md).
    assert atir["liver_xy_mm_median"] < 0.5
    assert o3d["liver_xy_mm_median"] < 3.0
    for acc in (atir, o3d):
        assert 5.0 < acc["liver_z_mm_median"] < 9.0


def check_sensors(data: dict[str, Any]) -> None:
    # --tiny: 5 US frames, 2 captures.
    counts = {"baseline/cv2.remap": 20, "us/model+slab": 5, "us/model+phantom": 5,
              "us/device": 5, "camera/render": 2, "camera/capture": 2}
    for key, n in counts.items():
        assert data[key]["n"] == n, key
        assert measured(data[key]["median_ms"]), key
    assert data["us/device"]["in_contact"] is True
    assert 0.0 < data["us/model+phantom"]["query_fraction"] <= 1.0
    assert 200_000 < data["camera/capture"]["points"] <= 640 * 480
    for key in ("memory/us_frame_peak_kib", "memory/us_tables_kib", "memory/capture_peak_kib",
                "memory/peak_rss_kib"):
        assert measured(data[key]), key


def check_sim_step(rows: list[dict[str, Any]]) -> None:
    # --tiny: 300 timed steps per case.
    assert [r["case"] for r in rows] == ["position/track", "position/hold", "torque",
                                         "contact.step", "arm.state()", "world.step()",
                                         "stepSimulation", "record: validated",
                                         "record: servo", "position/free"]
    for r in rows:
        assert r["steps"] == 300
        assert measured(r["median_us"]) and r["p10_us"] <= r["median_us"] <= r["p90_us"]
        assert r["rtf_bound"] == pytest.approx(1000.0 / r["median_us"])
    assert rows[6]["ratio_vs_stepSimulation"] == 1.0


def check_kst(data: dict[str, Any]) -> None:
    # --tiny: 50 round trips per command, 40 direct-servo and 6 impedance periods.
    assert data["failures"] == []
    for name in ("raw", "getJointsPositions", "jpEEfFrelEEF"):
        assert data["rtt"][name]["n"] == 50 and measured(data["rtt"][name]["median_ms"])
    assert [(k, s["periods"], s["nominal_period_ms"]) for k, s in data["servo"].items()] == [
        ("direct", 40, 5.0), ("impedance", 6, 30.0)]
    for s in data["servo"].values():
        assert measured(s["achieved_period_median_ms"]) and s["jitter_std_ms"] >= 0


def check_dynamixel(data: dict[str, Any]) -> None:
    # --tiny: 50 calls of each case.
    assert data["failures"] == [] and data["calls"] == 50
    assert list(data["cases"]) == ["raw", "sync_read", "sync_write", "driver_poll"]
    for case in data["cases"].values():
        assert case["n"] == 50 and measured(case["median_ms"])
    cases = data["cases"]
    # bus time is deterministic: 16 B out + 2 × 25 B back + 2 return delays at 57 600 baud
    assert cases["sync_read"]["bus_ms"] == pytest.approx(12.458, abs=0.01)
    assert cases["driver_poll"]["bus_ms"] > cases["sync_read"]["bus_ms"]


def check_igtl(data: dict[str, Any]) -> None:
    # --tiny: 30 frames of 512 x 512 uint8 (58 + 72 + 262144 bytes) at 60 Hz, and 30 live-view
    # hook calls per client case.
    assert data["failures"] == [] and data["frames"] == 30
    assert data["message_bytes"] == 58 + 72 + 512 * 512
    s = data["stream"]
    assert s["frames"] == 30 and 0 < s["fps"] <= s["rate_hz"] * 1.1
    assert s["reader"]["protocol_errors"] == 0 and s["reader"]["disconnects"] == 0
    assert s["reader"]["images"] >= 31  # the warm-up frame and the 30 timed ones
    assert measured(s["latency"]["median_ms"]) and measured(data["raw"]["median_ms"])
    assert s["receive"]["median_ms"] <= s["latency"]["median_ms"]
    assert measured(data["decode"]["median_ms"])
    lv = data["live_view"]
    assert list(lv) == ["baseline", "no_client", "reading_client", "stuck_client"]
    assert all(r["n"] == 30 and measured(r["median_ms"]) for r in lv.values())
    assert lv["no_client"]["sent_messages"] == 0 and lv["reading_client"]["sent_messages"] > 0
    assert data["live_view_goal_met"] is True


def check_realsense(data: dict[str, Any]) -> None:
    # --tiny: 5 framesets of 640 x 480 per case, written and played back.
    assert data["failures"] == [] and data["frames"] == 5
    rows = data["rows"]
    assert [r["case"] for r in rows] == ["aligned", "offset_imager"]
    for r in rows:
        assert r["played"] == r["frames"] == 5
        assert measured(r["capture_median_ms"]) and measured(r["write_ms_per_frame"])
        assert r["capture_p95_ms"] >= r["capture_median_ms"]
        # random colour does not compress: at least the raw 640 x 480 x 3 bytes per frameset
        assert r["file_kb_per_frame"] >= 640 * 480 * 3 / 1024
    assert rows[0]["max_depth_error_mm"] == 0.0  # z16 depth and PNG colour are lossless
    # The SDK facts the adapter works around: rs.align punches holes into depth that already
    # is in the colour geometry (a few % of the pixels; none would mean the SDK changed).
    holes = data["align_identity"]
    assert 0 < holes["holes"] < holes["valid_pixels"] / 10 and holes["valid_pixels"] == 307200
    losses = data["start_losses"]
    assert list(losses) == ["after_start", "before_start", "paused"]
    assert all(c["starts"] == 5 and 0 <= c["lost"] <= 5 for c in losses.values())


def check_nifti_atlas(data: dict[str, Any]) -> None:
    # --tiny: seed 0, both atlases up to the registration; the NIfTI atlas written from the
    # world's generated one puts the liver where the generated atlas does (a solid's centroid
    # does not depend on the meshing).
    assert data["tiny"] and data["failures"] == []
    world, nifti = data["runs"]
    assert (world["atlas"], nifti["atlas"]) == ("world", "nifti")
    for r in (world, nifti):
        assert r["status"] == "partial" and r["error"] is None and r["seed"] == 0
        assert 0.5 < r["fitness"] <= 1.0 and 0.9 < r["scale"] < 1.1
    assert abs(world["scale"] - nifti["scale"]) < 1e-3
    assert data["per_seed"][0]["liver_error_gap_mm"] < 1.0


def check_controller(data: dict[str, Any]) -> None:
    # --tiny: 2 repeats, holds of 0.2 s; a free move, a touch-down and a hold recorded.
    assert data["identical"] is True  # the loop's torques are the plain law's, bit for bit
    assert data["repeats"] == 2 and data["hold_s"] == 0.2
    assert data["periods"] > 1000 and 0 < data["moving_reference"] < data["periods"]
    assert [r["case"] for r in data["rows"]] == [
        "law", "damping refresh (per call)", "needle waits of 10 ms (per period)",
        "hold period (law + arm + watchdog)", "law inside the hold's periods",
        "hold period without the arm's servo"]
    for r in data["rows"]:
        assert measured(r["plain_us"]) and measured(r["loop_us"])
    assert all(len(v) == 2 and all(measured(x) for x in v) for v in data["times_us"].values())


def check_calibration_effect(data: dict[str, Any]) -> None:
    # --tiny: the table of the committed results (seeds 0-4), nothing run: 15 lesions needled
    # without calibration, 15 with, the means docs/results.md quotes.
    assert data["tiny"] and data["seeds"] == [0, 1, 2, 3, 4]
    without, with_ = data["pooled"]["without"], data["pooled"]["with"]
    assert (len(without), len(with_)) == (15, 15)
    assert round(sum(without) / len(without), 2) == 2.20
    assert round(sum(with_) / len(with_), 2) == 1.58
    for row in data["rows"]:  # issue 12's criteria, on every seed
        acc = row["accuracy"]
        assert acc["hand-eye"]["mm"] < 1.0 and acc["probe"]["mm"] < 1.0, row["seed"]
        assert acc["hand-eye"]["deg"] < 0.3 and acc["probe"]["deg"] < 0.3, row["seed"]
        assert abs(acc["guide"]["error_deg"]) < 0.5, row["seed"]  # swept in the water bath
        assert abs(acc["time-offset"]["error_ms"]) < 2.0, row["seed"]


CHECKS: dict[str, Callable[[Any], None]] = {
    "contact": check_contact, "controller": check_controller, "detection": check_detection,
    "end_to_end": check_end_to_end,
    "registration": check_registration, "sensors": check_sensors, "sim_step": check_sim_step,
    "kst": check_kst, "dynamixel": check_dynamixel, "igtl": check_igtl,
    "realsense": check_realsense, "nifti_atlas": check_nifti_atlas,
    "calibration_effect": check_calibration_effect,
}


def test_every_benchmark_has_its_checks():
    assert sorted(CHECKS) == [p.stem for p in SCRIPTS]


@pytest.mark.slow
@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_benchmark_runs_tiny(script, tmp_path):
    out = tmp_path / "out.json"
    res = subprocess.run([sys.executable, str(script), "--tiny", "--json", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.strip(), "a benchmark must print its table"
    CHECKS[script.stem](json.loads(out.read_text()))


def load(name: str) -> ModuleType:
    """Import ``benchmarks/<name>.py`` as a module (the scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "benchmarks"
                                                  / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_end_to_end_exits_nonzero_when_a_run_fails(monkeypatch, capsys):
    bench = load("end_to_end")

    def run_one(profile: str, seed: int, stop_after: Any, overrides: Any) -> dict[str, Any]:
        failed = seed == 1
        return {"profile": "p", "seed": seed, "status": "failed" if failed else "completed",
                "failed_step": "scan" if failed else None,
                "error_type": "ForceLimitExceeded" if failed else None,
                "error": "13 N" if failed else None, "lesions_found": 1, "targeted": 1,
                "hits": 1, "errors_mm": [0.5], "target_times_s": [10.0], "frames": 5,
                "frames_in_contact": 5, "wall_s": 1.0}

    monkeypatch.setattr(bench, "run_one", run_one)
    assert bench.main(["--profiles", "p.yaml", "--seeds", "1"]) == 0
    assert bench.main(["--profiles", "p.yaml", "--seeds", "2"]) == 1
    assert "p seed 1: failed, not completed (failed in scan: ForceLimitExceeded: 13 N)" \
        in capsys.readouterr().err
    # With --stop-after, "partial" is the expected status and "completed" is not.
    assert bench.main(["--profiles", "p.yaml", "--seeds", "1", "--stop-after", "scan"]) == 1


def test_contact_exits_nonzero_when_a_touchdown_misses_the_skin(monkeypatch, capsys):
    bench = load("contact")
    keys = ["force_mean_n", "force_sd_n", "force_min_n", "force_max_n", "out_of_contact_pct",
            "out_of_contact_time_pct", "frames_out_of_contact_pct", "tracking_error_mm",
            "wall_s", "sim_s", "real_time_factor", "completed_pct", "cpu_s",
            "cpu_us_per_period"]

    def run_sweep(controller: str, error_mm: float, seed: int, *_: Any) -> dict[str, Any]:
        return {"controller": controller, "surface_error_mm": error_mm, "seed": seed,
                "aborted": False, "abort_force_n": None,
                "touchdown_in_contact": controller == "position", **dict.fromkeys(keys, 1.0)}

    monkeypatch.setattr(bench, "run_sweep", run_sweep)
    assert bench.main(["--tiny", "--controllers", "position"]) == 0
    assert bench.main(["--tiny"]) == 1
    assert "impedance ±4 mm seed 0: the touch-down did not reach the skin" \
        in capsys.readouterr().err


def test_sensors_exits_nonzero_when_the_probe_is_off_the_skin(monkeypatch, capsys):
    bench = load("sensors")
    timing = {"median_ms": 1.0, "p90_ms": 1.0, "n": 1}
    us = {key: dict(timing) for key in ("baseline/cv2.remap", "us/model+slab",
                                        "us/model+phantom", "us/device")}
    us["us/device"]["in_contact"] = False
    monkeypatch.setattr(bench, "bench_ultrasound", lambda frames: us)
    monkeypatch.setattr(bench, "bench_camera", lambda captures: {})
    assert bench.main(["--tiny"]) == 1
    assert "us/device: the probe was not on the skin" in capsys.readouterr().err
    us["us/device"]["in_contact"] = True
    assert bench.main(["--tiny"]) == 0


def test_detection_exits_nonzero_when_a_cell_is_short_of_frames(monkeypatch, capsys):
    bench = load("detection")

    def run(sizes: Any, noises: Any, frames: int, seed: int) -> dict[str, Any]:
        cell = {"size_mm": 10.0, "noise": "default", "detector": "cht-cir", "frames": 4,
                "lesions": 0, "precision": 1.0, "recall": 1.0, "fp_per_frame": 0.0,
                "centre_error_mm_mean": None, "ms_median": None}
        return {"cells": [cell], "scans": [], "summary": {}}

    monkeypatch.setattr(bench, "run", run)
    assert bench.main(["--tiny"]) == 1
    assert "10 mm / default / cht-cir: only 4 of 6 frames could be posed" \
        in capsys.readouterr().err
    assert bench.main(["--frames", "4"]) == 0


def test_igtl_exits_nonzero_when_frames_fail_or_the_live_view_is_slow(monkeypatch, capsys):
    bench = load("igtl")
    stream = bench.stream

    def failing(frames, rate_hz, failures):
        out = stream(frames, rate_hz, failures)
        failures.append("frame(): DeviceTimeout: stale stream")
        return out

    monkeypatch.setattr(bench, "stream", failing)
    assert bench.main(["--tiny"]) == 1
    monkeypatch.setattr(bench, "stream", stream)
    monkeypatch.setattr(bench, "GOAL_MS", 0.0)
    assert bench.main(["--tiny"]) == 1
    assert "live view median" in capsys.readouterr().err
