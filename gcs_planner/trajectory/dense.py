"""Dense samples of a solved trajectory (trajectory.csv, plots, missions): every mesh interval of
every phase on a fixed grid, both ends included (see :func:`.solve.assemble`)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from gcs_planner.trajectory.problem import OptimalControlProblem

#: Dense samples per collocation point of each mesh interval (trajectory.csv's resolution).
DENSE_PER_POINT = 12


@lru_cache(maxsize=32)
def _dense_grid(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """σ grid of a degree-``n`` interval's dense samples, the state interpolation matrix onto it
    (nodes: the LGR points and the right end) and the control power basis (highest first)."""
    from gcs_planner.trajectory.collocation import lagrange_matrix, lgr_points

    sig = np.linspace(0.0, 1.0, DENSE_PER_POINT * n + 1)
    return sig, lagrange_matrix(np.append(lgr_points(n), 1.0), 2.0 * sig - 1.0).T, np.vander(sig, n).T


def dense_phase(problem: OptimalControlProblem, p: int, ph: Any, t0: float, t_next: float,
                 cscale: np.ndarray, samples: dict[str, list]) -> None:
    """Append phase ``p``'s dense samples (see :func:`.solve.assemble`) to ``samples``: an LGR phase's
    intervals by cached per-degree matrices and one physical conversion per phase; any other
    phase type through its ``evaluate``."""
    T = ph.duration_s
    nu = problem.n_controls
    pieces = ph.control_pieces()
    lgr = hasattr(ph, "interval") and hasattr(ph, "mesh")
    ts, xs, us = [], [], []
    for k, (s0, s1, c) in enumerate(pieces):
        if T * (s1 - s0) <= 1e-12 and (p or k):
            continue
        if lgr:
            xk, _, n = ph.interval(k)
            sig, lx, vu = _dense_grid(n)
            xs.append(xk @ lx)
            us.append((c * cscale[:, None]) @ vu)
        else:
            sig = np.linspace(0.0, 1.0, DENSE_PER_POINT * c.shape[1] + 1)
            xs.append(ph.evaluate(s0 + (s1 - s0) * sig)[0])
            cu = c * cscale[:, None]
            us.append(np.stack([np.polyval(cu[i], sig) for i in range(nu)]))
        tt = t0 + T * (s0 + (s1 - s0) * sig)
        tt[-1] = t_next if k == len(pieces) - 1 else t0 + T * s1
        ts.append(tt)
    if not ts:
        return
    tt = np.concatenate(ts)
    phys = problem.to_physical(p, np.hstack(xs))
    u = np.hstack(us)
    samples["t_s"].append(tt)
    for key in ("x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s"):
        samples[key].append(np.asarray(phys[key]) * np.ones(len(tt)))
    samples["u_heading_accel_rad_s2"].append(u[0])
    samples["u_accel_m_s2"].append(u[1] if nu == 2 else np.zeros(len(tt)))
    samples["phase"].append(np.full(len(tt), p))
