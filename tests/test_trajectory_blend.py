"""Corridor blending: the corridor lower bound, pruning and the parallel worker keep the same result."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_planner.trajectory import SolveOptions, VehicleLimits, solve_blended
from gcs_planner.trajectory import blend as blend_mod
from gcs_planner.trajectory.blend import corridor_lower_bound_s, corridor_shortest_length_m
from gcs_planner.trajectory.canonical import l_corridor, straight_corridor
from gcs_planner.trajectory.guess import samples_line_arc
from gcs_planner.trajectory.problem import Corridor

PAPER = VehicleLimits.paper()


class _Seed:
    """A duck-typed planning SeedPath over a corridor."""

    def __init__(self, corridor, points, radius_m):
        self.corridor = [type("T", (), {"vertices_m": t})() for t in corridor.triangles_m]
        self.start_xy_m, self.goal_xy_m = corridor.start_xy_m, corridor.goal_xy_m
        self.radius_m = radius_m
        self._pts = points
        self.length_m = float(samples_line_arc(points, radius_m).s_m[-1])

    def sample(self, spacing_m):
        return samples_line_arc(self._pts, self.radius_m, spacing_m)


def test_straight_corridor_bound_is_the_straight_line() -> None:
    cor = straight_corridor(200.0, 40.0, 5)
    assert corridor_shortest_length_m(cor) == pytest.approx(190.0, rel=1e-12)
    assert corridor_lower_bound_s(cor, PAPER) == pytest.approx(190.0 / PAPER.speed_max_m_s)


def test_l_corridor_bound_is_straight_when_it_can_be_and_wraps_the_corner_otherwise() -> None:
    # goal in plain sight of the start: the straight line
    cor = l_corridor(goal_xy_m=(70.0, 196.0))
    assert corridor_shortest_length_m(cor) == pytest.approx(math.hypot(78.0, 196.0), rel=1e-12)
    # goal behind the inner corner (10, 50): start → corner → goal
    cor = l_corridor(goal_xy_m=(20.0, 196.0))
    assert corridor_shortest_length_m(cor) == pytest.approx(math.hypot(18.0, 50.0) + math.hypot(10.0, 146.0),
                                                            rel=1e-12)


def test_bound_of_a_random_zigzag_strip_is_at_most_the_centre_polyline() -> None:
    rng = np.random.default_rng(7)
    for _ in range(5):
        xs = np.cumsum(rng.uniform(20, 60, 8))
        ys = rng.uniform(-40, 40, 8)
        sec = [((x, y + 15), (x, y - 15)) for x, y in zip(xs, ys, strict=True)]
        from gcs_planner.trajectory.canonical import chain_from_sections

        cor = Corridor(tuple(chain_from_sections(sec)), (xs[0] + 1, ys[0]), (xs[-1] - 1, ys[-1]))
        centre = np.column_stack([xs, ys])
        centre[0, 0] += 1
        centre[-1, 0] -= 1
        poly = float(np.hypot(*np.diff(centre, axis=0).T).sum())
        length = corridor_shortest_length_m(cor)
        assert math.hypot(*(centre[-1] - centre[0])) - 1e-9 <= length <= poly + 1e-9


def _two_corridors():
    short = straight_corridor(200.0, 40.0, 4)
    # the same strip, but a much longer one: its bound is above the short one's optimum
    long = straight_corridor(400.0, 40.0, 6)
    long = Corridor(long.triangles_m, short.start_xy_m, (395.0, 0.0))
    return (_Seed(long, [long.start_xy_m, long.goal_xy_m], 20.96),
            _Seed(short, [short.start_xy_m, short.goal_xy_m], 6.99))


def test_blend_prunes_a_candidate_whose_bound_cannot_win() -> None:
    slow, fast = _two_corridors()
    out = solve_blended(slow, fast, limits=PAPER, obstacles=[], options=SolveOptions(), parallel=False)
    by = {c.label: c for c in out.candidates}
    assert out.best_label == "min-speed-radius"
    assert by["max-speed-radius"].result is None and by["max-speed-radius"].skipped
    assert by["max-speed-radius"].lower_bound_s > out.best.objective_s
    full = solve_blended(slow, fast, limits=PAPER, obstacles=[], options=SolveOptions(), prune=False,
                         parallel=False)
    assert all(c.result is not None for c in full.candidates)
    assert full.best_label == out.best_label and full.best.objective_s == pytest.approx(out.best.objective_s)
    assert by["max-speed-radius"].solve_time_s == 0.0 and out.compute_time_s == by["min-speed-radius"].solve_time_s


def test_blend_worker_process_gives_the_same_candidates(monkeypatch) -> None:
    if not blend_mod._can_fork():
        pytest.skip("no fork start method / single CPU here: the worker path cannot run")
    monkeypatch.setattr(blend_mod, "_idle_cpu", lambda: True)
    slow, fast = _two_corridors()
    par = solve_blended(slow, fast, limits=PAPER, obstacles=[], prune=False, parallel=True)
    seq = solve_blended(slow, fast, limits=PAPER, obstacles=[], prune=False, parallel=False)
    assert par.parallel and not seq.parallel
    for a, b in zip(par.candidates, seq.candidates, strict=True):
        assert a.label == b.label and a.verified and b.verified
        assert a.result.objective_s == pytest.approx(b.result.objective_s, rel=1e-9)
        assert a.solve_time_s > 0
