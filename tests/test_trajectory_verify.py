"""The verification's re-integration (exact polynomial pieces + quadrature) against solve_ivp."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.trajectory import Scenario, VehicleLimits
from gcs_planner.trajectory.reintegration import ControlHistory, _clipped_subpieces, reintegrate

PAPER = VehicleLimits.paper()


def _history(rng: np.random.Generator, scenario: Scenario, pieces: int, amplitude: float) -> ControlHistory:
    """Random cubic control pieces that overshoot the limits by up to ``amplitude`` × the cap."""
    caps = np.array([PAPER.heading_accel_max_rad_s2, PAPER.accel_max_m_s2])
    nu = 1 if scenario is Scenario.HEADING else 2
    breaks = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 6.0, pieces))])
    coeffs = [rng.uniform(-amplitude, amplitude, (nu, 4)) * caps[:nu, None] for _ in range(pieces)]
    return ControlHistory(breaks, coeffs, -caps[:nu], caps[:nu])


@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
@pytest.mark.parametrize("amplitude", [0.3, 2.5])
def test_fast_reintegration_matches_tight_solve_ivp(scenario, amplitude, monkeypatch) -> None:
    import gcs_planner.trajectory.reintegration as verify

    rng = np.random.default_rng(7)
    hist = _history(rng, scenario, 25, amplitude)
    t_end = hist.t_end
    t_eval = np.unique(np.concatenate([np.linspace(0.0, t_end, 400), rng.uniform(0, t_end, 50)]))
    # start near the turn-rate cap and mid speed: the ω / v limiters engage now and then
    start = [10.0, -5.0, 0.3, 0.9 * PAPER.turn_rate_max_rad_s, 6.0]
    ref = reintegrate(hist, start, t_end, t_eval, scenario, PAPER, rtol=1e-13, atol=1e-13, method="solve_ivp")

    def no_ivp(*args, **kwargs):
        raise AssertionError("the fast path fell back to solve_ivp")

    monkeypatch.setattr(verify, "solve_ivp", no_ivp)
    fast = reintegrate(hist, start, t_end, t_eval, scenario, PAPER)
    assert np.all(np.isfinite(fast))
    # clip and limiter events are located by polynomial roots: agreement ~1e-8 m, better than
    # solve_ivp at its default tolerances (the discontinuous limiter costs it accuracy)
    assert np.abs(fast[:2] - ref[:2]).max() < 1e-6  # m
    assert np.abs(fast[2:] - ref[2:]).max() < 1e-7  # rad, rad/s, m/s
    assert np.abs(fast[3]).max() <= PAPER.turn_rate_max_rad_s * (1 + 1e-12)
    if scenario is Scenario.SPEED:
        assert PAPER.speed_min_m_s * (1 - 1e-12) <= fast[4].min() <= fast[4].max() <= PAPER.speed_max_m_s * (1 + 1e-12)
    if amplitude > 1:  # the limiters did act
        assert np.isclose(np.abs(fast[3]).max(), PAPER.turn_rate_max_rad_s, rtol=1e-12)


def test_fast_reintegration_is_exact_without_limiters() -> None:
    rng = np.random.default_rng(3)
    hist = _history(rng, Scenario.HEADING, 20, 0.5)  # clipped controls, ω far from its cap
    t_eval = np.linspace(0.0, hist.t_end, 300)
    start = [0.0, 0.0, 1.0, 0.0, PAPER.speed_max_m_s]
    fast = reintegrate(hist, start, hist.t_end, t_eval, Scenario.HEADING, PAPER)
    ref = reintegrate(hist, start, hist.t_end, t_eval, Scenario.HEADING, PAPER, rtol=1e-13, atol=1e-13,
                      method="solve_ivp")
    assert np.abs(fast[3]).max() < 0.9 * PAPER.turn_rate_max_rad_s
    assert np.abs(fast[:2] - ref[:2]).max() < 1e-7


def test_clipped_subpieces_cut_at_the_limit_crossings() -> None:
    cap = PAPER.heading_accel_max_rad_s2
    # u(σ) = 4 cap (σ − ½): above +cap for σ > ¾, below −cap for σ < ¼
    hist = ControlHistory(np.array([0.0, 2.0]), [np.array([[4 * cap, -2 * cap]])], np.array([-cap]), np.array([cap]))
    subs = _clipped_subpieces(hist, 0)
    assert [(round(a, 12), round(b, 12)) for a, b, _ in subs] == [(0.0, 0.25), (0.25, 0.75), (0.75, 1.0)]
    assert subs[0][2][0].tolist() == [-cap] and subs[2][2][0].tolist() == [cap]
    mid = subs[1][2][0]  # the polynomial on the middle third, in its own σ' ∈ [0, 1]
    assert np.polyval(mid, 0.0) == pytest.approx(-cap) and np.polyval(mid, 1.0) == pytest.approx(cap)
    with pytest.raises(ValueError, match="method"):
        reintegrate(hist, [0, 0, 0, 0, 5.0], 2.0, np.array([0.0, 1.0]), Scenario.HEADING, PAPER, method="rk4")


def test_vectorised_control_evaluation_matches_the_scalar_one() -> None:
    rng = np.random.default_rng(5)
    hist = _history(rng, Scenario.SPEED, 12, 2.0)
    hist.coeffs[3] = [row[2:] for row in hist.coeffs[3]]  # a lower-degree piece among them
    t = np.concatenate([rng.uniform(-1.0, hist.t_end + 1.0, 200), hist.breaks])
    assert np.allclose(hist.evaluate(t), np.array([hist(x) for x in t]), atol=1e-15)


def test_exact_pieces_and_solve_ivp_fallbacks_chain_correctly(monkeypatch) -> None:
    import gcs_planner.trajectory.reintegration as verify

    rng = np.random.default_rng(11)
    hist = _history(rng, Scenario.SPEED, 20, 2.0)
    t_eval = np.linspace(0.0, hist.t_end, 500)
    start = [3.0, 4.0, -0.5, 0.2, 7.0]
    ref = reintegrate(hist, start, hist.t_end, t_eval, Scenario.SPEED, PAPER, rtol=1e-13, atol=1e-13,
                      method="solve_ivp")
    exact = verify._exact_subpiece
    calls = []

    def sometimes(*args, **kwargs):  # every third sub-piece "has too many events"
        calls.append(1)
        return None if len(calls) % 3 == 0 else exact(*args, **kwargs)

    monkeypatch.setattr(verify, "_exact_subpiece", sometimes)
    mixed = reintegrate(hist, start, hist.t_end, t_eval, Scenario.SPEED, PAPER)
    assert len(calls) >= 6
    assert np.abs(mixed[:2] - ref[:2]).max() < 1e-4
    assert np.abs(mixed[2:] - ref[2:]).max() < 1e-4


@pytest.mark.parametrize("scenario", [Scenario.HEADING, Scenario.SPEED])
def test_solve_ivp_restarted_at_exact_events_agrees_and_is_not_worse(scenario) -> None:
    """The exact run's kink / jump times as solve_ivp restart points (the final verification
    after a refinement check): same trajectory, at least as close to the exact one, and a hint
    that is no event at all (or outside the span) changes nothing beyond the tolerances."""
    rng = np.random.default_rng(11)
    hist = _history(rng, scenario, 12, 2.5)
    t_eval = np.unique(np.concatenate([np.linspace(0.0, hist.t_end, 300), rng.uniform(0, hist.t_end, 30)]))
    start = [0.0, 0.0, 0.2, 0.9 * PAPER.turn_rate_max_rad_s, 6.0]
    events: list[float] = []
    exact = reintegrate(hist, start, hist.t_end, t_eval, scenario, PAPER, events_out=events)
    assert events and all(0.0 < t < hist.t_end for t in events)
    plain = reintegrate(hist, start, hist.t_end, t_eval, scenario, PAPER, method="solve_ivp")
    hinted = reintegrate(hist, start, hist.t_end, t_eval, scenario, PAPER, method="solve_ivp", events_s=events)
    assert np.all(np.isfinite(hinted))
    err_plain = np.abs(plain[:2] - exact[:2]).max()
    err_hinted = np.abs(hinted[:2] - exact[:2]).max()
    assert err_hinted <= max(err_plain, 1e-6)
    assert err_hinted < 1e-4  # m
    bogus = reintegrate(hist, start, hist.t_end, t_eval, scenario, PAPER, method="solve_ivp",
                        events_s=[-1.0, 0.37 * hist.t_end, hist.t_end + 5.0])
    assert np.abs(bogus[:2] - plain[:2]).max() < 1e-3


def test_control_bound_is_checked_between_collocation_points() -> None:
    """A control that is 0 at both ends of its 2 s interval (where a check at collocation points
    could look) but peaks above the limit in the middle: the check sees the peak and when, and
    integrates the excess (what clipping changes in ω).  At 1.2 × the limit that change is 0.1 %
    of ω_max or more: refused; at 1.01 × it is far below: accepted, the peak still reported."""
    from gcs_planner.trajectory.verify import verify

    cap = PAPER.heading_accel_max_rad_s2
    start = [0.0, 0.0, 0.0, 0.0, PAPER.speed_max_m_s]
    sig = np.linspace(0.0, 1.0, 200_001)

    def check(peak: float):
        c = np.array([[-4.0 * peak * cap, 4.0 * peak * cap, 0.0]])  # 4 peak σ(1 - σ)
        hist = ControlHistory(np.array([0.0, 2.0]), [c], np.array([-cap]), np.array([cap]))
        ver = verify(control=hist, start_state=start, duration_s=2.0, state_t_s=np.array([0.0]),
                     state_xy_m=np.array([[0.0, 0.0]]), limits=PAPER, scenario=Scenario.HEADING,
                     obstacles=())
        excess = np.maximum(np.polyval(c[0], sig) - cap, 0.0)
        d_omega = 2.0 * float(np.sum(excess[1:] + excess[:-1]) / 2 * (sig[1] - sig[0]))
        return ver, dict(ver.details), d_omega

    ver, d, d_omega = check(1.2)
    assert not ver.bounds_ok and not ver.verified
    assert d["control_peak_excess_rel"] == pytest.approx(0.2, rel=1e-9)
    assert d["control_peak_excess_t_s"] == pytest.approx(1.0, abs=0.01)
    assert d["control_violation_rel"] == pytest.approx(d_omega / PAPER.turn_rate_max_rad_s, rel=1e-6)
    assert d["control_violation_rel"] > 1e-3
    ver, d, d_omega = check(1.01)
    assert ver.bounds_ok and ver.verified
    assert d["control_peak_excess_rel"] == pytest.approx(0.01, rel=1e-6)
    assert d["control_violation_rel"] == pytest.approx(d_omega / PAPER.turn_rate_max_rad_s, rel=1e-4)


def test_each_phase_is_reintegrated_from_its_own_start() -> None:
    """With anchors, the error is each phase's own: integrated from the start alone, the second
    phase's end is 3 m off (the drift a long route accumulates); re-started from the second
    phase's own start state, nothing is off."""
    from gcs_planner.trajectory.verify import verify

    v = PAPER.speed_max_m_s
    zero = [np.zeros((1, 1))]
    hist = ControlHistory(np.array([0.0, 5.0, 10.0]), zero * 2, np.array([-1.0]), np.array([1.0]))
    t = np.array([0.0, 5.0, 10.0])
    xy = np.array([[0.0, 0.0], [5 * v, 0.0], [10 * v, 3.0]])
    start = [0.0, 0.0, 0.0, 0.0, v]
    kw = dict(control=hist, start_state=start, duration_s=10.0, state_t_s=t, state_xy_m=xy,
              limits=PAPER, scenario=Scenario.HEADING, obstacles=())
    whole = verify(**kw)
    assert whole.max_reintegration_error_m == pytest.approx(3.0, abs=1e-6)
    anchored = verify(**kw, anchors=[(0.0, start), (5.0, [5 * v, 3.0, 0.0, 0.0, v])])
    assert anchored.max_reintegration_error_m == pytest.approx(0.0, abs=1e-6)
    assert dict(anchored.details)["reintegrated_segments"] == 2
