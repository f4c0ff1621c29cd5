"""planning.shortest: the exact reference's Dijkstra agrees with scipy's, also on parallel edges,
unreachable targets and zero weights; both of its paths (heap, scipy above the edge threshold)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from gcs_planner.planning import shortest
from gcs_planner.planning.shortest import shortest_length


def _scipy_reference(n, eu, ev, ew, s, t):
    # parallel edges: the shortest counts (csgraph would add them up through COO -> CSR)
    best = {}
    for u, v, w in zip(eu.tolist(), ev.tolist(), ew.tolist(), strict=True):
        best[(u, v)] = min(w, best.get((u, v), math.inf))
    if not best:
        return math.inf if s != t else 0.0
    uu, vv = zip(*best, strict=True)
    m = coo_matrix((list(best.values()), (uu, vv)), shape=(n, n)).tocsr()
    return float(dijkstra(m, directed=True, indices=s)[t])


@pytest.mark.parametrize("use_scipy", [False, True])
@pytest.mark.parametrize("seed", range(12))
def test_matches_scipy_on_random_graphs(monkeypatch, seed, use_scipy):
    if use_scipy:
        monkeypatch.setattr(shortest, "SCIPY_ABOVE_EDGES", 0)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 60))
    m = int(rng.integers(0, 4 * n))
    eu = rng.integers(0, n, m)
    ev = rng.integers(0, n, m)
    ew = rng.uniform(0.0, 10.0, m)
    if m > 3:
        ew[:2] = 0.0  # zero-length edges are edges
        eu[3], ev[3] = eu[2], ev[2]  # a parallel edge
    for s, t in ((0, 1), (1, 0), (n - 1, 0)):
        want = _scipy_reference(n, eu, ev, ew, s, t)
        got = shortest_length(n, eu, ev, ew, s, t)
        if math.isinf(want):
            assert math.isinf(got)
        else:
            assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_parallel_edges_take_the_shortest_and_direction_counts():
    # 0 -> 1 twice (5 and 2), 1 -> 2 (1); 2 -> 0 only: no way back to 0 from 0's side
    eu, ev, ew = [0, 0, 1, 2], [1, 1, 2, 0], [5.0, 2.0, 1.0, 1.0]
    assert shortest_length(3, eu, ev, ew, 0, 2) == 3.0
    assert shortest_length(3, eu, ev, ew, 2, 1) == 3.0
    assert shortest_length(3, [0], [1], [1.0], 1, 0) == math.inf
    assert shortest_length(2, [], [], [], 0, 0) == 0.0


@pytest.mark.parametrize("args", [
    (3, [0], [3], [1.0], 0, 1),     # endpoint outside
    (3, [0], [1], [-1.0], 0, 1),    # negative weight
    (3, [0, 1], [1], [1.0], 0, 1),  # lengths differ
    (3, [0], [1], [1.0], 0, 5),     # target outside
])
def test_bad_graphs_are_refused(args):
    with pytest.raises(ValueError):
        shortest_length(*args)
