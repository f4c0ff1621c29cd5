"""The footprint-merge graph's connected components (numpy) match scipy's on random graphs."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from gcs_planner.maps.obstacles import _component_labels


def _partition(labels: np.ndarray) -> set[frozenset[int]]:
    groups: dict[int, set[int]] = {}
    for node, label in enumerate(labels):
        groups.setdefault(int(label), set()).add(node)
    return {frozenset(g) for g in groups.values()}


def test_component_labels_match_scipy_on_random_graphs() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 150))
        m = int(rng.integers(0, 2 * n))
        i = np.concatenate([rng.integers(0, n, m), np.arange(n)])
        j = np.concatenate([rng.integers(0, n, m), np.arange(n)])
        _, ref = connected_components(coo_matrix((np.ones(i.size), (i, j)), shape=(n, n)),
                                      directed=False)
        assert _partition(_component_labels(n, i, j)) == _partition(ref)


def test_a_long_chain_is_one_component() -> None:
    n = 5000
    i = np.arange(n - 1)[::-1]
    labels = _component_labels(n, i, i + 1)
    assert set(labels.tolist()) == {0}
