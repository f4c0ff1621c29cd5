"""Can the vehicle fly a trajectory as sampled?  The worst violation of its profile's limits.

The test is on the samples alone: speed within ``[speed_min, speed_max]``, ``|heading rate| <=
turn_rate_max``, and the finite differences ``Δv/Δt`` and ``Δω/Δt`` within ``accel_max`` and
``heading_accel_max``.  A finite difference is the mean of the derivative over its interval,
so it never exceeds the true derivative's largest magnitude there: a violation found here is a
real one.  Two samples at the same time with different speeds or heading rates are a step
(an infinite rate).  Seeds (tangent lines and arcs re-timed at max speed) break these limits at
every line–arc junction and every speed change; the plan labels them
``dynamically_feasible: false`` with the worst violation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcs_planner.plan.bundle import DynamicViolation

#: Relative slack on each limit (sampling and round-off).
RELATIVE_TOLERANCE = 0.01


def _worst(values: np.ndarray, limit: float, times: np.ndarray, quantity: str):
    if len(values) == 0 or not limit > 0:
        return None
    mag = np.abs(values)
    k = int(np.argmax(mag))
    if mag[k] <= limit * (1.0 + RELATIVE_TOLERANCE) + 1e-12:
        return None
    return DynamicViolation(quantity, float(values[k]), float(limit), float(times[k]))


def dynamic_violation(traj: Any, limits: Any) -> DynamicViolation | None:
    """The worst violation (largest value/limit) of ``limits`` by ``traj``'s samples, or None.

    ``traj`` has arrays ``t_s``, ``speed_m_s``, ``heading_rate_rad_s``; ``limits`` the fields
    ``speed_max_m_s``, ``speed_min_m_s``, ``turn_rate_max_rad_s``, ``heading_accel_max_rad_s2``,
    ``accel_max_m_s2`` (SI).
    """
    t = np.asarray(traj.t_s, float)
    v = np.asarray(traj.speed_m_s, float)
    w = np.asarray(traj.heading_rate_rad_s, float)
    dt = np.diff(t)
    dv, dw = np.diff(v), np.diff(w)
    tiny = 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        acc = np.where(dt > tiny, dv / np.where(dt > tiny, dt, 1.0),
                       np.where(np.abs(dv) > 1e-9, np.sign(dv) * math.inf, 0.0))
        wacc = np.where(dt > tiny, dw / np.where(dt > tiny, dt, 1.0),
                        np.where(np.abs(dw) > 1e-9, np.sign(dw) * math.inf, 0.0))
    mid = t[:-1]
    over_speed = np.where(v > limits.speed_max_m_s, v, np.where(v < limits.speed_min_m_s, v, 0))
    candidates = [
        _worst(acc, limits.accel_max_m_s2, mid, "accel_m_s2"),
        _worst(wacc, limits.heading_accel_max_rad_s2, mid, "heading_accel_rad_s2"),
        _worst(w, limits.turn_rate_max_rad_s, t, "turn_rate_rad_s"),
    ]
    if np.any(over_speed != 0):
        k = int(np.argmax(np.abs(over_speed)))
        lim = limits.speed_max_m_s if v[k] > limits.speed_max_m_s else limits.speed_min_m_s
        if abs(v[k] - lim) > lim * RELATIVE_TOLERANCE:
            candidates.append(DynamicViolation("speed_m_s", float(v[k]), float(lim), float(t[k])))
    found = [c for c in candidates if c is not None]
    return max(found, key=lambda c: c.ratio) if found else None
