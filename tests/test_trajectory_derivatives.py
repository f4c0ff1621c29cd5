"""The assembled NLP derivatives equal CasADi's own; a chord cutting an obstacle corner is a violation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from shapely.geometry import Polygon

from gcs_planner.trajectory.canonical import l_corridor
from gcs_planner.trajectory.collocation import LGRTranscription, PhaseMesh
from gcs_planner.trajectory.limits import Scenario, VehicleLimits
from gcs_planner.trajectory.problem import OptimalControlProblem
from gcs_planner.trajectory.verify import signed_clearance_m

PAPER = VehicleLimits.paper()


@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_assembled_derivatives_match_casadi_ad(scenario) -> None:
    pr = OptimalControlProblem(l_corridor(), PAPER, scenario)
    # mixed degrees and a repeated degree in several phases: grouping, shared points, shared τ
    meshes = [PhaseMesh((0.3, 0.7), (4, 6)) if p % 2 else PhaseMesh((0.2, 0.5, 0.3), (5, 4, 4))
              for p in range(pr.n_phases)]
    tr = LGRTranscription(pr, meshes, regularization=3e-2)
    w = ca.MX.sym("w", tr.n_w)
    par = ca.MX.sym("p", 1 + 4 * pr.n_phases + sum(len(m.degrees) for m in meshes))
    # rebuild the graph (f, g) and the assembled derivatives on fresh symbols
    built = tr._build(False)
    nlp_f = built.solver.get_function("nlp_f")
    nlp_g = built.solver.get_function("nlp_g")
    f = nlp_f(x=w, p=par)["f"]
    g = nlp_g(x=w, p=par)["g"]
    lam_f = ca.MX.sym("lf")
    lam_g = ca.MX.sym("lg", g.shape[0])
    ref_grad = ca.Function("rg", [w, par], [ca.gradient(f, w)])
    ref_jac = ca.Function("rj", [w, par], [ca.jacobian(g, w)])
    ref_hess = ca.Function("rh", [w, par, lam_f, lam_g], [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), w)[0])])
    rng = np.random.default_rng(1)
    x0 = rng.uniform(0.1, 0.9, tr.n_w)
    p0 = tr.parameters(5.0)
    lf0, lg0 = 0.7, rng.normal(size=g.shape[0])
    grad_fn = built.solver.get_function("nlp_grad_f")
    jac_fn = built.solver.get_function("nlp_jac_g")
    hess_fn = built.solver.get_function("nlp_hess_l")
    assert np.allclose(np.asarray(grad_fn(x0, p0)[1]).ravel(), np.asarray(ref_grad(x0, p0)).ravel(), atol=1e-12)
    assert np.allclose(jac_fn(x0, p0)[1].full(), ref_jac(x0, p0).full(), atol=1e-12)
    mine = hess_fn(x0, p0, lf0, lg0).full()
    ref = ref_hess(x0, p0, lf0, lg0).full()
    assert np.abs(ref).max() > 1e-3
    assert np.allclose(mine, ref, atol=1e-11)


def test_chord_through_an_obstacle_corner_is_negative_clearance() -> None:
    box = Polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    # samples outside, the segment between them cuts the corner: chord (9.5, 10)–(10, 9.5), 0.25 m deep
    cut = np.array([[9.0, 10.5], [10.5, 9.0]])
    assert signed_clearance_m(cut, [box]) == pytest.approx(-0.25, abs=1e-9)
    touch = np.array([[10.0, 12.0], [10.0, 11.0], [10.0, 10.0]])
    assert signed_clearance_m(touch, [box]) == 0.0
    clear = np.array([[12.0, 0.0], [12.0, 5.0]])
    assert signed_clearance_m(clear, [box]) == pytest.approx(2.0)
