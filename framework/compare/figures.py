"""The comparison's figures (matplotlib, Agg canvas, no pyplot state): targeting errors per
target and mode as box plots, and the contact force over the scan per mode."""

from __future__ import annotations

from typing import Any

from autobiopsy.compare.summary import AttemptData, identify_targets, needles_of, target_order


def errors_by_target(data: list[AttemptData]) -> dict[str, dict[str, list[float]]]:
    """Profile -> target name (:func:`identify_targets`) -> the ground-truth targeting errors
    of its needles, mm."""
    names = identify_targets(data)
    out: dict[str, dict[str, list[float]]] = {}
    for d in sorted(data, key=lambda d: d.spec.index):
        per = out.setdefault(d.spec.name, {})
        if d.outcome is None:
            continue
        for r, _ in needles_of(d):
            if r.get("error_m") is not None:
                name = names[(d.spec.name, d.spec.index, r["lesion_label"])]
                per.setdefault(name, []).append(1e3 * r["error_m"])
    return out


def error_boxplot(data: list[AttemptData]) -> Any:
    """A ``Figure``: per target, one box of targeting errors (mm) per mode, side by side."""
    from matplotlib.figure import Figure

    errors = errors_by_target(data)
    names = list(errors)
    targets = sorted({t for per in errors.values() for t in per}, key=target_order)
    fig = Figure(figsize=(max(5.0, 1.4 * len(targets) * max(1, len(names)) + 1.5), 4.0))
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(names))
    colours = [f"C{i}" for i in range(len(names))]
    labelled = False
    for j, name in enumerate(names):
        pos = [i + (j - (len(names) - 1) / 2) * width for i in range(len(targets))]
        values = [errors[name].get(t, []) for t in targets]
        kept = [(p, v) for p, v in zip(pos, values, strict=True) if v]
        if not kept:
            continue
        box = ax.boxplot([v for _, v in kept], positions=[p for p, _ in kept],
                         widths=width * 0.85, patch_artist=True, manage_ticks=False)
        for patch in box["boxes"]:
            patch.set_facecolor(colours[j])
            patch.set_alpha(0.5)
        ax.plot([], [], color=colours[j], lw=8, alpha=0.5, label=name)
        labelled = True
    ax.set_ylim(bottom=0.0)
    ax.set_xticks(range(len(targets)), targets)
    ax.set_xlabel("target")
    ax.set_ylabel("targeting error (mm)")
    ax.set_title("Targeting error per target and mode (ground truth)")
    if labelled:
        ax.legend(loc="upper right", fontsize="small")
    ax.grid(axis="y", alpha=0.3)
    if not targets:
        ax.text(0.5, 0.5, "no measured needle", ha="center", va="center",
                transform=ax.transAxes)
    fig.tight_layout()
    return fig


def force_plot(data: list[AttemptData], desired_n: dict[str, float] | None = None) -> Any:
    """A ``Figure``: one panel per mode, the axial contact force at every scan frame of every
    attempt against the time since that attempt's first scan frame (arm clock, s)."""
    from matplotlib.figure import Figure

    names = list(dict.fromkeys(d.spec.name for d in data))
    fig = Figure(figsize=(7.0, 2.4 * max(1, len(names)) + 0.6))
    axes = [fig.add_subplot(len(names) or 1, 1, i + 1) for i in range(max(1, len(names)))]
    for ax, name in zip(axes, names, strict=False):
        traces = [d.force for d in sorted(data, key=lambda d: d.spec.index)
                  if d.spec.name == name and d.outcome is not None and d.force]
        for trace in traces:
            t0 = trace[0][0]
            ax.plot([t - t0 for t, _, _ in trace], [f for _, f, _ in trace], lw=0.8,
                    alpha=0.6)
        if desired_n and name in desired_n:
            ax.axhline(desired_n[name], color="k", ls="--", lw=0.8, label="desired")
            ax.legend(loc="upper right", fontsize="small")
        ax.set_title(f"{name}: contact force over the scan ({len(traces)} attempts)",
                     fontsize="medium")
        ax.set_ylabel("force (N)")
        ax.grid(alpha=0.3)
        if not traces:
            ax.text(0.5, 0.5, "no scan frames", ha="center", va="center",
                    transform=ax.transAxes)
    axes[-1].set_xlabel("time since the first scan frame (s, arm clock)")
    fig.tight_layout()
    return fig
