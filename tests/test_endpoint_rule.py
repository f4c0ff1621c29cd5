"""One endpoint rule: the daemon's up-front check is the seed's (issue 14), including the
clearance from the area's boundary that the daemon's own copy used to leave out."""

from __future__ import annotations

import pytest
import shapely

from gcs_planner.errors import InputError
from gcs_planner.planning import NavMesh, plan_seed
from gcs_planner.presets import CHICAGO_PAPER, geodata_dir
from gcs_planner.service.daemon.checks import EndpointChecker
from gcs_planner.service.daemon.models import PlanRequestBody


@pytest.fixture(scope="module")
def checker():
    return EndpointChecker(str(geodata_dir() / CHICAGO_PAPER.map_file), "chicago-paper")


def _near_boundary(checker, inset_m: float):
    """A point ``inset_m`` inside the area's south edge, far from every obstacle."""
    x0, y0, x1, _ = checker.area.bounds
    union = shapely.union_all(list(checker.planning_obstacles))
    for f in range(1, 40):
        p = shapely.Point(x0 + (x1 - x0) * f / 40, y0 + inset_m)
        if union.distance(p) > 60.0:
            return p.x, p.y
    raise AssertionError("no open stretch along the south edge")


def _body(start_xy):
    return PlanRequestBody.model_validate(
        {"preset": "chicago-paper", "start": {"x_m": start_xy[0], "y_m": start_xy[1]}}).normalized()


def test_daemon_refuses_an_endpoint_too_close_to_the_area_boundary_as_the_seed_does(checker):
    xy = _near_boundary(checker, 3.0)
    problems = checker.problems(_body(xy))
    assert [p.field for p in problems] == ["start"]
    msg = problems[0].message
    assert "3.00 m from the nearest obstacle or area boundary" in msg
    assert "less than the clearance radius" in msg
    # the seed search refuses it with the same words
    mesh = NavMesh.build(checker.area, list(checker.planning_obstacles))
    goal = _near_boundary(checker, 200.0)
    with pytest.raises(InputError) as exc:
        plan_seed(mesh, xy, goal, 20.96)
    assert str(exc.value) in msg


def test_daemon_accepts_an_endpoint_that_keeps_the_clearance(checker):
    assert checker.problems(_body(_near_boundary(checker, 40.0))) == []
