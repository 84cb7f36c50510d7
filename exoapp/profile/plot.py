"""The preview figure (thesis Fig. 17-18): desired muscle force, actuator torque, cylinder
force over the range of motion, one line per velocity; unattainable points marked.

Drawn with matplotlib's object API on an Agg canvas (no pyplot, no GUI, no global backend
switch), so it works headless and inside a running application.
"""

from __future__ import annotations

import math
from pathlib import Path

from exoapp.errors import InputError
from exoapp.profile.preview import PreviewData

__all__ = ["plot_preview"]


def plot_preview(data: PreviewData, path: str | Path, *, dpi: int = 120) -> Path:
    """Write the preview figure of ``data`` to ``path`` (PNG, or any format by suffix)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    p = Path(path)
    if p.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise InputError(f"plot file '{p}': use a .png, .pdf or .svg name")
    fig = Figure(figsize=(7.0, 8.5))
    FigureCanvasAgg(fig)
    ax_f, ax_t, ax_c = fig.subplots(3, 1, sharex=True)
    x = [math.degrees(k) for k in data.knee_rad]
    for c in data.curves:
        for mu, ys in c.desired_N:
            label = c.label if len(c.desired_N) == 1 else f"{mu}, {c.label}"
            ax_f.plot(x, ys, label=label)
        line, = ax_t.plot(x, c.actuator_torque_Nm, label=c.label)
        ax_c.plot(x, c.cylinder_force_N, color=line.get_color(), label=c.label)
        bad = [i for i, ok in enumerate(c.attainable) if not ok]
        for ax, ys in ((ax_t, c.actuator_torque_Nm), (ax_c, c.cylinder_force_N)):
            pts = [(x[i], ys[i]) for i in bad if math.isfinite(ys[i])]
            if pts:
                ax.plot([a for a, _ in pts], [b for _, b in pts], "x", color="red",
                        markersize=5, label=None)
    if data.torque_capacity_Nm is not None:
        ax_t.plot(x, [hi for _, hi in data.torque_capacity_Nm], "k--", linewidth=1,
                  label=f"{data.device} capacity (resisting)")
    if data.cylinder_range_N is not None:
        lo, hi = data.cylinder_range_N
        ax_c.axhline(lo, color="k", linestyle="--", linewidth=1,
                     label=f"{data.device} pull capacity")
        ax_c.axhline(hi, color="k", linestyle=":", linewidth=1,
                     label=f"{data.device} push capacity")
    ax_f.set_ylabel("desired muscle force (N)")
    ax_t.set_ylabel("actuator knee torque (N m)\n+ = flexing (resists extension)")
    ax_c.set_ylabel("cylinder force (N)\n+ = push, - = pull")
    ax_c.set_xlabel("knee angle (deg; 0 = straight)")
    if not any(math.isfinite(v) for c in data.curves for v in c.cylinder_force_N):
        ax_c.text(0.5, 0.5, "no device (or no attainable point)", ha="center",
                  va="center", transform=ax_c.transAxes)
    for ax in (ax_f, ax_t, ax_c):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    who = f"model {data.model}, subject {data.subject or 'none (massless leg)'}, " \
          f"device {data.device or 'none'}"
    fig.suptitle(f"{data.title}\n{who}; red x = unattainable or unsafe", fontsize=10)
    fig.tight_layout()
    try:
        fig.savefig(p, dpi=dpi)
    except OSError as e:
        raise InputError(f"cannot write plot file '{p}': {e.strerror or e}") from e
    return p
