"""The warm-start transfer's one-sided interpolation equals PhaseSolution.evaluate."""

from __future__ import annotations

import numpy as np

from gcs_planner.trajectory import mesh as M
from gcs_planner.trajectory.collocation import PhaseMesh, PhaseSolution


def test_interpolate_states_or_controls_alone_equals_evaluate() -> None:
    rng = np.random.default_rng(5)
    pm = PhaseMesh((0.25, 0.35, 0.4), (4, 7, 5))
    ph = PhaseSolution(pm, rng.normal(size=(6, pm.n_collocation + 1)), rng.normal(size=(2, pm.n_collocation)), 9.0)
    s = np.concatenate([rng.uniform(0.0, 1.0, 50), pm.breaks(), pm.state_points(), [-0.1, 1.2]])
    x, u = ph.evaluate(s)
    np.testing.assert_array_equal(M._interpolate(ph, s, states=True), x)
    np.testing.assert_array_equal(M._interpolate(ph, s, states=False), u)


def test_transfer_onto_a_refined_mesh_keeps_the_interpolants() -> None:
    rng = np.random.default_rng(6)
    old = PhaseMesh((0.5, 0.5), (4, 4))
    ph = PhaseSolution(old, rng.normal(size=(5, old.n_collocation + 1)), rng.normal(size=(1, old.n_collocation)), 4.0)
    new = PhaseMesh((0.5, 0.25, 0.25), (4, 5, 5))
    got = M.transfer(ph, new)
    x, _ = ph.evaluate(new.state_points())
    _, u = ph.evaluate(new.state_points()[:-1])
    np.testing.assert_array_equal(got.x, x)
    np.testing.assert_array_equal(got.u, u)
    assert got.duration_s == 4.0 and got.mesh == new
