"""Altitude and speed profile along the route (distance flown on the x axis)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs_planner.units import m_to_ft  # noqa: E402


def plot_profile(path: Path, traj, *, cruise_alt_m: float, alt_cap_m: float, cutoff_m: float,
                 title: str = "") -> None:
    """Two panels: altitude above home with the cap and obstacle cut-off; speed vs distance."""
    x, y = np.asarray(traj.x_m), np.asarray(traj.y_m)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), dpi=110, sharex=True)
    a1.plot(s, np.full_like(s, cruise_alt_m), color="#1f3fb4", linewidth=2,
            label=f"cruise altitude {cruise_alt_m:.1f} m ({m_to_ft(cruise_alt_m):.0f} ft)")
    a1.axhline(alt_cap_m, color="#d62728", linestyle="--",
               label=f"altitude cap {alt_cap_m:.1f} m ({m_to_ft(alt_cap_m):.0f} ft)")
    a1.axhline(cutoff_m, color="#555555", linestyle=":",
               label=f"obstacle cut-off {cutoff_m:.1f} m ({m_to_ft(cutoff_m):.0f} ft)")
    a1.set_ylabel("altitude above home (m)")
    a1.set_ylim(0, alt_cap_m * 1.15)
    a1.legend(loc="lower right", fontsize=8)
    a1.grid(alpha=0.3)
    a2.plot(s, traj.speed_m_s, color="#1f3fb4", linewidth=1.8, label="speed")
    a2.set_ylabel("speed (m/s)")
    # from zero: millimetre-per-second ripples must not look like speed changes
    a2.set_ylim(0.0, 1.15 * float(np.max(traj.speed_m_s)))
    a2.ticklabel_format(axis="y", useOffset=False)
    a2.set_xlabel("distance along route (m)")
    a2.grid(alpha=0.3)
    a2.legend(loc="lower right", fontsize=8)
    sec = a2.secondary_yaxis("right", functions=(lambda v: v / 0.3048, lambda f: f * 0.3048))
    sec.set_ylabel("speed (ft/s)")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
