"""trajectory.csv re-integrates: an integrator written here (RK4, not the project's), fed only the
CSV's first state and its control columns interpolated as the README says (linear between rows,
two rows at one time = a jump), reproduces every row's state within 1 m, in both scenarios."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from gcs_planner.enums import Scenario
from gcs_planner.plan import read_bundle
from gcs_planner.service.pipeline import run_plan
from gcs_planner.service.request import Method, chicago_paper_request

pytestmark = pytest.mark.slow


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def integrate(c: dict[str, np.ndarray], substeps: int = 8) -> np.ndarray:
    """States (N, 5) x, y, heading, heading rate, speed at every row's time, from row 0's state
    and the control columns only."""
    t, ua, upsi = c["t_s"], c["u_accel_m_s2"], c["u_heading_accel_rad_s2"]
    s = np.array([c["x_m"][0], c["y_m"][0], c["heading_rad"][0], c["heading_rate_rad_s"][0],
                  c["speed_m_s"][0]])

    def f(state, psi, a):
        x, y, h, w, v = state
        return np.array([v * math.cos(h), v * math.sin(h), w, psi, a])

    out = [s.copy()]
    for i in range(len(t) - 1):
        dt = t[i + 1] - t[i]
        if dt > 0:
            # within a row pair the controls are linear from row i's value to row i+1's
            h = dt / substeps
            for j in range(substeps):
                def u(tau, i=i, dt=dt):
                    r = tau / dt
                    return ((1 - r) * upsi[i] + r * upsi[i + 1], (1 - r) * ua[i] + r * ua[i + 1])
                t0 = j * h
                k1 = f(s, *u(t0))
                k2 = f(s + h / 2 * k1, *u(t0 + h / 2))
                k3 = f(s + h / 2 * k2, *u(t0 + h / 2))
                k4 = f(s + h * k3, *u(t0 + h))
                s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(s.copy())
    return np.array(out)


@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_trajectory_csv_reproduces_its_states_from_its_controls(tmp_path, scenario):
    bundle = run_plan(chicago_paper_request(method=Method.OPTIMAL, scenario=scenario), tmp_path,
                      write_figures=False)
    assert bundle.uploadable(), bundle.error
    c = read_csv(tmp_path / "trajectory.csv")
    t = c["t_s"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(bundle.objective_s, abs=1e-6)
    # both sides of control jumps: rows sharing a time exist, and the controls differ there
    same = np.flatnonzero(np.diff(t) == 0)
    assert len(same) > 0
    jumps = np.abs(c["u_heading_accel_rad_s2"][same + 1] - c["u_heading_accel_rad_s2"][same])
    assert jumps.max() > 1e-4
    # the last sample is the goal
    assert (c["x_m"][-1], c["y_m"][-1]) == pytest.approx(bundle.query.goal.xy_m, abs=0.05)
    got = integrate(c)
    pos_err = np.hypot(got[:, 0] - c["x_m"], got[:, 1] - c["y_m"])
    heading_err = np.abs((got[:, 2] - c["heading_rad"] + math.pi) % (2 * math.pi) - math.pi)
    print(f"{scenario.value}: max position error {pos_err.max():.3f} m, heading "
          f"{heading_err.max():.2e} rad, speed {np.abs(got[:, 4] - c['speed_m_s']).max():.2e} m/s")
    assert pos_err.max() < 1.0
    assert heading_err.max() < 0.01
    assert np.abs(got[:, 3] - c["heading_rate_rad_s"]).max() < 1e-3
    assert np.abs(got[:, 4] - c["speed_m_s"]).max() < 0.01
    # the control columns are the polynomials as they are, never clipped: where plan.json
    # reports a peak excess over a limit, the CSV shows it (up to its sampling), never more
    v = read_bundle(tmp_path).verification
    assert v.bounds_ok and v.control_violation_rel is not None and v.control_violation_rel <= 1e-3
    peak = v.control_peak_excess_rel
    lim = bundle.limits
    caps = {"u_heading_accel_rad_s2": lim.heading_accel_max_rad_s2, "u_accel_m_s2": lim.accel_max_m_s2}
    shown = max(float(np.abs(c[k]).max()) / cap - 1.0 for k, cap in caps.items())
    assert shown <= peak + 1e-9
    if peak > 1e-3:
        assert shown > 0.0, "the CSV's controls were clipped"
