"""Dense samples (trajectory.csv's rows): the per-degree matrix path of an LGR phase gives the
samples of its own interpolants, the same as evaluating the phase piece by piece."""

from __future__ import annotations

import numpy as np

from gcs_planner.trajectory import VehicleLimits
from gcs_planner.trajectory.collocation import PhaseMesh, PhaseSolution
from gcs_planner.trajectory.dense import DENSE_PER_POINT, dense_phase
from gcs_planner.trajectory.limits import Scenario
from gcs_planner.trajectory.problem import OptimalControlProblem, corridor_from_triangles

KEYS = ("t_s", "x_m", "y_m", "heading_rad", "heading_rate_rad_s", "speed_m_s",
        "u_heading_accel_rad_s2", "u_accel_m_s2", "phase")


class _Opaque:
    """An LGR phase seen only through the generic interface (evaluate / control_pieces)."""

    def __init__(self, ph: PhaseSolution) -> None:
        self.ph = ph
        self.duration_s = ph.duration_s

    def evaluate(self, s):
        return self.ph.evaluate(s)

    def control_pieces(self):
        return self.ph.control_pieces()


def _problem(scenario: Scenario) -> OptimalControlProblem:
    tri = [np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]])]
    corridor = corridor_from_triangles(tri, (10.0, 10.0), (40.0, 30.0))
    return OptimalControlProblem(corridor, VehicleLimits.paper(), scenario)


def _samples(problem, ph, t0=3.0, t1=None):
    out = {k: [] for k in KEYS}
    dense_phase(problem, 0, ph, t0, t0 + ph.duration_s if t1 is None else t1, problem.control_scale(), out)
    return {k: np.concatenate(v) for k, v in out.items()}


def test_lgr_matrix_path_matches_piecewise_evaluation() -> None:
    rng = np.random.default_rng(3)
    for scenario in (Scenario.HEADING, Scenario.SPEED):
        pr = _problem(scenario)
        mesh = PhaseMesh((0.2, 0.5, 0.3), (4, 6, 3))
        ph = PhaseSolution(mesh, rng.uniform(0.1, 0.8, (pr.n_states, mesh.n_collocation + 1)),
                           rng.uniform(-1.2, 1.2, (pr.n_controls, mesh.n_collocation)), 12.5)
        fast, ref = _samples(pr, ph), _samples(pr, _Opaque(ph))
        assert len(fast["t_s"]) == sum(DENSE_PER_POINT * n + 1 for n in mesh.degrees)
        np.testing.assert_array_equal(fast["t_s"], ref["t_s"])
        np.testing.assert_array_equal(fast["phase"], ref["phase"])
        for k in KEYS:
            np.testing.assert_allclose(fast[k], ref[k], rtol=1e-12, atol=1e-9, err_msg=k)
        # the phase's end row is stamped with the next phase's start time
        assert fast["t_s"][-1] == 3.0 + 12.5
        # both sides of each interval joint are rows (state continuous, controls may jump)
        joints = np.nonzero(np.diff(fast["t_s"]) == 0.0)[0]
        assert len(joints) == len(mesh.degrees) - 1
        np.testing.assert_allclose(fast["x_m"][joints], fast["x_m"][joints + 1], atol=1e-9)
