"""The batched per-pass interval errors equal the one-interval reference on solved passes."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.trajectory import mesh as M
from gcs_planner.trajectory.canonical import l_corridor
from gcs_planner.trajectory.guess import samples_line_arc
from gcs_planner.trajectory.limits import VehicleLimits
from gcs_planner.trajectory.solve import SolveOptions, solve_corridor

PAPER = VehicleLimits.paper()


@pytest.mark.parametrize("scenario", ["heading", "speed"])
def test_pass_errors_match_interval_errors_on_every_pass(scenario, monkeypatch) -> None:
    cor = l_corridor()
    guess = samples_line_arc([cor.start_xy_m, (40.0, 0.0), cor.goal_xy_m], 25.0)
    seen = []
    ref_fn = M.pass_errors

    def spy(problem, phases, *, tolerance):
        out = ref_fn(problem, phases, tolerance=tolerance)
        seen.append((problem, phases, tolerance, out))
        return out

    monkeypatch.setattr(M, "pass_errors", spy)
    res = solve_corridor(cor, guess, limits=PAPER, scenario=scenario, options=SolveOptions(start_heading_rad=0.0))
    assert res.verified and res.mesh_refinements >= 1
    assert len(seen) == res.mesh_refinements + 1
    flagged = 0
    for problem, phases, tol, out in seen:
        assert len(out) == len(phases)
        for p, (ph, got) in enumerate(zip(phases, out, strict=True)):
            want = M.interval_errors(problem, p, ph, tolerance=tol)
            assert got.shape == want.shape
            assert np.array_equal(np.sign(got), np.sign(want))  # the switch flags too
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0)
            flagged += int((want < 0).sum())
    assert max(float(np.abs(e).max()) for e in seen[0][3]) > seen[0][2]  # the first pass was refined
    assert flagged > 0  # intervals with a switch inside (the negative errors) were compared
