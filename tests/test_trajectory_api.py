"""Result types, seed re-timing, progress, blending and the states figure (small problems)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.errors import ConfigError, InputError
from gcs_planner.trajectory import (
    Scenario,
    SolveOptions,
    SolveProgress,
    VehicleLimits,
    seed_trajectory,
    solve_blended,
)
from gcs_planner.trajectory.canonical import straight_corridor
from gcs_planner.trajectory.guess import retime_seed, samples_line_arc
from gcs_planner.trajectory.solve import solve_corridor

PAPER = VehicleLimits.paper()


class _Seed:
    """A duck-typed planning SeedPath over a canonical corridor."""

    def __init__(self, corridor, points, radius_m):
        self.corridor = [type("T", (), {"vertices_m": t})() for t in corridor.triangles_m]
        self.start_xy_m, self.goal_xy_m = corridor.start_xy_m, corridor.goal_xy_m
        self.radius_m = radius_m
        self._pts = points
        self.length_m = float(samples_line_arc(points, radius_m).s_m[-1])

    def sample(self, spacing_m):
        return samples_line_arc(self._pts, self.radius_m, spacing_m)


def test_vehicle_limits_validate_and_paper_values() -> None:
    lim = VehicleLimits.paper()
    assert lim.turn_radius_m(lim.speed_max_m_s) == pytest.approx(20.96, abs=0.01)
    assert lim.turn_radius_m(lim.speed_min_m_s) == pytest.approx(6.99, abs=0.01)
    with pytest.raises(ConfigError, match="speed_min_m_s"):
        VehicleLimits(3.0, 5.0, 0.4, 0.01, 0.6)
    with pytest.raises(ConfigError, match="accel_max_m_s2"):
        VehicleLimits(9.0, 3.0, 0.4, 0.01, -1.0)
    assert Scenario.parse("SPEED") is Scenario.SPEED
    with pytest.raises(ConfigError, match="heading"):
        Scenario.parse("fast")


def test_retime_recipe_speeds_and_rate_limits() -> None:
    path = samples_line_arc([(0, 0), (100, 0), (100, 100)], PAPER.turn_radius_m(PAPER.speed_min_m_s), 0.5)
    tm = retime_seed(path, PAPER, Scenario.SPEED)
    on_arc = np.abs(path.curvature_1_m) > 0
    assert tm.speed_m_s[~on_arc].max() == pytest.approx(PAPER.speed_max_m_s)
    assert tm.speed_m_s[on_arc].min() == pytest.approx(PAPER.speed_min_m_s)
    assert np.abs(tm.heading_rate_rad_s).max() <= PAPER.turn_rate_max_rad_s + 1e-12
    assert np.abs(tm.u_heading_accel_rad_s2).max() <= PAPER.heading_accel_max_rad_s2 + 1e-12
    assert np.all(tm.u_accel_m_s2 == 0)
    flat = retime_seed(path, PAPER, Scenario.HEADING)
    assert flat.duration_s == pytest.approx(path.s_m[-1] / PAPER.speed_max_m_s, rel=1e-3)


def test_result_resample_progress_and_figure(tmp_path) -> None:
    cor = straight_corridor(200.0, 40.0, 4)
    guess = samples_line_arc([cor.start_xy_m, cor.goal_xy_m], 10.0)
    seen: list[SolveProgress] = []
    res = solve_corridor(cor, guess, limits=PAPER, scenario="speed", progress=seen.append)
    assert seen and all(p.iteration >= 1 for p in seen)
    assert seen[-1].objective_s == pytest.approx(res.objective_s, rel=1e-3)
    assert all(0.0 <= p.fraction < 1.0 for p in seen) and "iteration" in str(seen[-1])
    uni = res.resample(0.5)
    assert np.allclose(np.diff(uni.t_s)[:-1], 0.5)
    assert uni.t_s[-1] == pytest.approx(res.t_s[-1])
    assert uni.x_m[-1] == pytest.approx(res.x_m[-1])
    with pytest.raises(InputError):
        res.resample(0.0)
    from gcs_planner.figures.states import plot_states

    seed = _Seed(cor, [cor.start_xy_m, cor.goal_xy_m], 10.0)
    out = plot_states(tmp_path / "states.png", res, seed_trajectory(seed, PAPER, "speed"), limits=PAPER)
    assert out.exists() and out.stat().st_size > 10_000


def test_blend_keeps_the_faster_verified_corridor() -> None:
    wide = straight_corridor(200.0, 40.0, 4)
    # a longer dog-leg stands in for the "other" corridor: same start and goal
    slow = _Seed(wide, [wide.start_xy_m, (100.0, 12.0), wide.goal_xy_m], 6.99)
    fast = _Seed(wide, [wide.start_xy_m, wide.goal_xy_m], 20.96)
    out = solve_blended(fast, slow, limits=PAPER, obstacles=[], options=SolveOptions())
    assert len(out.candidates) == 2 and all(c.verified for c in out.candidates)
    assert out.best.objective_s == min(c.result.objective_s for c in out.candidates)
    assert out.best.scenario is Scenario.SPEED
    assert {c.label for c in out.candidates} == {"max-speed-radius", "min-speed-radius"}


def test_seed_trajectory_constant_speed_is_the_paper_triplanner_time() -> None:
    cor = straight_corridor(200.0, 40.0, 4)
    seed = _Seed(cor, [cor.start_xy_m, (100.0, 10.0), cor.goal_xy_m], 6.99)
    st = seed_trajectory(seed, PAPER, "speed", constant_speed=True)
    assert st.verification is None and st.method == "seed"
    assert st.objective_s == pytest.approx(seed.length_m / PAPER.speed_min_m_s, rel=2e-3)
    assert st.phase[0] == 0 and st.phase[-1] == len(seed.corridor) - 1


def test_states_figure_labels_the_solid_curve(tmp_path, monkeypatch) -> None:
    import gcs_planner.figures.states as states

    cor = straight_corridor(200.0, 40.0, 4)
    seed = _Seed(cor, [cor.start_xy_m, cor.goal_xy_m], 10.0)
    retimed = seed_trajectory(seed, PAPER, "heading")
    kept = []
    monkeypatch.setattr(states.plt, "close", kept.append)
    states.plot_states(tmp_path / "a.png", retimed, limits=PAPER, optimal_label="seed (re-timed)")
    states.plot_states(tmp_path / "b.png", retimed, retimed, limits=PAPER)
    labels = [[t.get_text() for t in fig.axes[0].get_legend().get_texts()] for fig in kept]
    assert labels[0] == ["seed (re-timed)"]
    assert labels[1][:2] == ["seed guess (re-timed)", "optimal"]
    with pytest.raises(ValueError, match="optimal_label"):
        states.plot_states(tmp_path / "c.png", retimed, optimal_label="")


def test_reported_verification_is_reintegrated_by_solve_ivp(monkeypatch) -> None:
    """The verification a result carries comes from scipy's solve_ivp (the independent check),
    whatever integrator the refinement loop used; and both integrators agree."""
    import gcs_planner.trajectory.reintegration as reint

    calls = {"n": 0}
    real = reint.solve_ivp

    def counting(*args, **kwargs):
        calls["n"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(reint, "solve_ivp", counting)
    cor = straight_corridor(200.0, 40.0, 4)
    guess = samples_line_arc([cor.start_xy_m, cor.goal_xy_m], 10.0)
    res = solve_corridor(cor, guess, limits=PAPER, scenario="heading")
    assert calls["n"] > 0
    assert res.verification.verified
    exact = solve_corridor(cor, guess, limits=PAPER, scenario="heading",
                           options=SolveOptions(verify_method="auto"))
    assert exact.verification.max_reintegration_error_m == pytest.approx(
        res.verification.max_reintegration_error_m, abs=1e-4)
