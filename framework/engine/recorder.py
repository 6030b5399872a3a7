"""The run folder: resolved profile, ``report.json`` rewritten after every step, a log, the
scan log and images, written as the run goes so that a crash keeps what was measured."""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from autobiopsy.model import RGBDCapture, TrialReport, UltrasoundFrame
from autobiopsy.model.perception import Detection


def default_run_dir(profile_name: str, root: str | Path = "runs") -> Path:
    """``runs/<profile>-<YYYYmmdd-HHMMSS>`` (suffixed when it already exists)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{profile_name or 'profile'}-{stamp}"
    out, n = base, 1
    while out.exists():
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class RunRecorder:
    """Writes one run folder.

    Layout: ``profile.yaml`` (resolved), ``report.json``, ``run.log``, ``scan.jsonl`` (one line
    per US frame: index, time, probe pose, contact, detections), ``frames/`` (PNG),
    ``capture_rgb.png``/``capture_depth.png``, and exported volumes and markups.
    """

    def __init__(self, run_dir: Path) -> None:
        self.dir = run_dir
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "frames").mkdir(exist_ok=True)
        self.log_handler = logging.FileHandler(self.dir / "run.log", encoding="utf-8")
        self.log_handler.setFormatter(
            logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        self._scan = (self.dir / "scan.jsonl").open("a", encoding="utf-8")

    def write_profile(self, data: dict[str, Any]) -> None:
        """The resolved profile as YAML."""
        _atomic_write(self.dir / "profile.yaml", yaml.safe_dump(data, sort_keys=False))

    def write_report(self, report: TrialReport) -> None:
        """Rewrite ``report.json`` atomically."""
        _atomic_write(self.dir / "report.json", report.model_dump_json(indent=2))

    def frame(self, frame: UltrasoundFrame, detections: list[Detection], save_png: bool) -> None:
        """Append one scan frame to ``scan.jsonl`` (and write its PNG when asked)."""
        entry = {
            "index": frame.index,
            "timestamp": frame.timestamp,
            "in_contact": frame.in_contact,
            "probe_pose": None if frame.probe_pose is None else frame.probe_pose.matrix.tolist(),
            "detections": [
                {"center_px": d.center_px.tolist(), "radius_px": d.radius_px, "score": d.score,
                 "pixels": len(d.pixels)}
                for d in detections
            ],
        }
        if save_png:
            name = f"frames/frame_{frame.index:05d}.png"
            cv2.imwrite(str(self.dir / name), frame.image)
            entry["png"] = name
        self._scan.write(json.dumps(entry) + "\n")
        self._scan.flush()

    def capture(self, capture: RGBDCapture) -> dict[str, str]:
        """RGB and depth (16-bit, millimetres) PNGs of the RGB-D capture."""
        cv2.imwrite(str(self.dir / "capture_rgb.png"), capture.rgb[:, :, ::-1])
        depth_mm = np.clip(capture.depth * 1000.0, 0, 65535).astype(np.uint16)
        cv2.imwrite(str(self.dir / "capture_depth.png"), depth_mm)
        return {"rgb": "capture_rgb.png", "depth": "capture_depth.png"}

    def save_array(self, name: str, array: np.ndarray) -> str:
        """Save ``array`` as ``name`` (.npy) and return the relative path."""
        np.save(self.dir / name, array)
        return name

    def close(self) -> None:
        """Flush and close the files."""
        self._scan.close()
        self.log_handler.close()
