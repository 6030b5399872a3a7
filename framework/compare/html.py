"""``compare.html``: the summary, the table, the failed attempts and the figures in one
self-contained page (:mod:`autobiopsy.reporting.page`: inline CSS, images as data URIs, no
external reference)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def write_html(path: Path, summary: dict[str, Any], figures: dict[str, tuple[str, bytes]]
               ) -> Path:
    """Write ``compare.html``.

    Args:
        path: the page's file.
        summary: the ``summary.json`` content.
        figures: name -> (caption, PNG bytes), in page order.
    """
    from autobiopsy.reporting.page import Page

    profiles = summary["profiles"]
    names = [p["profile"] for p in profiles]
    phantoms = summary.get("phantoms")
    page = Page(f"Comparison: {' vs '.join(names)}",
                f"{summary['attempts']} attempts per mode, run seeds {summary['seeds'][0]}"
                f"–{summary['seeds'][-1]}"
                + (f", {phantoms} randomised phantoms" if phantoms else "")
                + (f"; overrides: {', '.join(summary['sets'])}" if summary.get("sets") else ""))

    targets = page.section("Targets (Table I)")
    targets.paragraph("Targeting error: distance from the true target centre to the needle "
                      "line (ground truth), mean ± SD over the needles, mm; time per target "
                      "on the arm's clock, s; coordinates in the robot base frame, mm.")
    keys: dict[str, dict[str, Any]] = {}
    for p in profiles:
        for t in p["per_target"]:
            keys.setdefault(t["target"], {})[p["profile"]] = t
    head = ["target", "coordinates (mm)"]
    for n in names:
        head += [f"{n} error (mm)", f"{n} time (s)", f"{n} successes / needles"]
    rows: list[list[object]] = []
    for key, per in keys.items():
        first = next(iter(per.values()))
        row: list[object] = [key, ", ".join(f"{v:.1f}" for v in first["coordinates_mm"])]
        for n in names:
            t = per.get(n)
            row += (["–"] * 3 if t is None else
                    [_pm(t["mean_error_mm"], t["sd_error_mm"]), _f(t["mean_time_s"], 1),
                     f"{t['successes']} / {t['needles']}"])
        rows.append(row)
    overall: list[object] = ["overall", ""]
    for p in profiles:
        overall += [_pm(p["mean_error_mm"], p["sd_error_mm"]), _f(p["mean_time_s"], 1),
                    f"{p['successes']} / {p['targets_attempted']}"]
    rows.append(overall)
    targets.table(head, rows)

    modes = page.section("Modes")
    fields = [("attempts", "attempts"), ("attempts_ended", "ended"),
              ("attempts_failed", "failed"), ("attempts_not_run", "not run"),
              ("true_targets", "true targets"), ("successes", "successes"),
              ("targets_attempted", "needles"), ("hits", "hits"),
              ("false_lesions", "false lesions"), ("missed", "missed lesions"),
              ("out_of_contact_pct", "frames out of contact (%)"),
              ("path_out_of_contact_pct", "path out of contact (%)"),
              ("force_mean_n", "force mean (N)"), ("force_sd_n", "force SD (N)"),
              ("force_max_n", "force max (N)")]
    modes.table(["", *names], [[label, *[_f(p[k], 2) for p in profiles]] for k, label in fields])

    failed = [(p["profile"], f) for p in profiles for f in p["failed"]]
    if failed:
        fs = page.section("Failed attempts")
        fs.table(["profile", "attempt", "status", "step", "error"],
                 [[n, f["attempt"], f["status"], f["failed_step"] or "",
                   f"{f['error_type']}: {f['error']}"] for n, f in failed])

    figs = page.section("Figures")
    for caption, png in figures.values():
        figs.image(png, caption)
    return page.write(path)


def _f(v: Any, digits: int) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _pm(mean: float | None, sd: float | None) -> str:
    if mean is None:
        return "–"
    return f"{mean:.2f}" + ("" if sd is None else f" ± {sd:.2f}")
