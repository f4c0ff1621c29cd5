"""State and control histories (the paper's Figures 8 and 11): seed guess dashed vs the optimum.

Panels: heading (deg), heading rate (deg/s), heading acceleration ψ (deg/s²), and for the speed
scenario also speed (m/s) and speed rate a (m/s²).  Limits drawn as dotted lines.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

OPT_COLOR = "#1f3fb4"
SEED_COLOR = "#d62728"
LIMIT_COLOR = "#555555"


def plot_states(path: Path | str, optimal: Any, seed: Any | None = None, *, limits: Any | None = None,
                title: str = "", optimal_label: str = "optimal") -> Path:
    """Write ``states.png``-style histories of ``optimal`` (and the ``seed`` guess, dashed).

    Parameters
    ----------
    path : Path
        Output PNG.
    optimal, seed : TrajectoryResult-like
        Objects with ``t_s``, ``heading_rad``, ``heading_rate_rad_s``, ``u_heading_accel_rad_s2``,
        ``speed_m_s``, ``u_accel_m_s2`` and ``scenario``.
    limits : VehicleLimits, optional
        Draws ±ω_max, ±ψ_max, the speed limits and ±a_max.
    optimal_label : str
        Legend label of the solid curve — e.g. "seed (re-timed)" when no optimal trajectory
        exists and the re-timed seed is drawn in its place.
    """
    if not isinstance(optimal_label, str) or not optimal_label.strip():
        raise ValueError(f"plot_states optimal_label must be a non-empty string, got {optimal_label!r}")
    speed = getattr(getattr(optimal, "scenario", None), "value", "heading") == "speed"
    rows = [("heading_rad", "heading (deg)", np.degrees, None),
            ("heading_rate_rad_s", "heading rate ω (deg/s)", np.degrees,
             "turn_rate_max_rad_s"),
            ("u_heading_accel_rad_s2", "heading accel. ψ (deg/s²)", np.degrees,
             "heading_accel_max_rad_s2")]
    if speed:
        rows += [("speed_m_s", "speed (m/s)", None, None),
                 ("u_accel_m_s2", "speed rate a (m/s²)", None, "accel_max_m_s2")]
    fig, axes = plt.subplots(len(rows), 1, figsize=(10, 2.1 * len(rows) + 0.8), dpi=110, sharex=True)
    for ax, (name, label, conv, lim_name) in zip(axes, rows, strict=True):
        f = conv if conv is not None else (lambda a: a)
        if seed is not None:
            ax.plot(seed.t_s, f(np.asarray(getattr(seed, name))), color=SEED_COLOR, linestyle="--",
                    linewidth=1.3, label="seed guess (re-timed)")
        ax.plot(optimal.t_s, f(np.asarray(getattr(optimal, name))), color=OPT_COLOR, linewidth=1.6,
                label=optimal_label)
        if limits is not None and lim_name is not None:
            cap = float(f(np.asarray(getattr(limits, lim_name))))
            ax.axhline(cap, color=LIMIT_COLOR, linestyle=":", linewidth=1, label="limit")
            ax.axhline(-cap, color=LIMIT_COLOR, linestyle=":", linewidth=1)
        if limits is not None and name == "speed_m_s":
            ax.axhline(limits.speed_max_m_s, color=LIMIT_COLOR, linestyle=":", linewidth=1, label="limit")
            ax.axhline(limits.speed_min_m_s, color=LIMIT_COLOR, linestyle=":", linewidth=1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out)
    plt.close(fig)
    return out
