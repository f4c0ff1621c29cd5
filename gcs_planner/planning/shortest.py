"""Single-pair shortest path length on a sparse directed graph (Dijkstra with a binary heap).

The exact reference (:mod:`.reference`) needs one source-target distance on a graph of a few
thousand tangent edges per query.  ``scipy.sparse.csgraph`` does that, but importing it costs a
fresh ``gcs-planner plan`` process several tenths of a second (``scipy.sparse`` and
``scipy.sparse.linalg`` come with it) for a search that takes milliseconds here.  Graphs above
:data:`SCIPY_ABOVE_EDGES` edges still go to scipy, where its compiled loop wins.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numpy.typing import ArrayLike

#: Edge count above which scipy's compiled Dijkstra is used (its import is then the smaller cost).
SCIPY_ABOVE_EDGES = 200_000


def shortest_length(n_nodes: int, tails: ArrayLike, heads: ArrayLike, weights: ArrayLike,
                    source: int, target: int) -> float:
    """Length of the shortest directed path ``source`` → ``target`` (``inf`` when there is none).

    Edge ``i`` runs from ``tails[i]`` to ``heads[i]`` with non-negative ``weights[i]``; of
    parallel edges the shortest counts.  Stops as soon as ``target`` is settled."""
    eu = np.asarray(tails, dtype=np.int64)
    ev = np.asarray(heads, dtype=np.int64)
    ew = np.asarray(weights, dtype=float)
    if not (eu.shape == ev.shape == ew.shape and eu.ndim == 1):
        raise ValueError("tails, heads and weights must be 1-D arrays of one length")
    if not 0 <= source < n_nodes or not 0 <= target < n_nodes:
        raise ValueError(f"source {source} / target {target} outside 0..{n_nodes - 1}")
    if eu.size and (eu.min() < 0 or ev.min() < 0 or max(eu.max(), ev.max()) >= n_nodes):
        raise ValueError("edge endpoint outside the graph")
    if eu.size and float(ew.min()) < 0.0:
        raise ValueError("negative edge weight")
    if eu.size > SCIPY_ABOVE_EDGES:
        return _scipy_length(n_nodes, eu, ev, ew, source, target)
    order = np.argsort(eu, kind="stable")
    first = np.searchsorted(eu[order], np.arange(n_nodes + 1)).tolist()
    to = ev[order].tolist()
    w = ew[order].tolist()
    dist = [math.inf] * n_nodes
    dist[source] = 0.0
    done = bytearray(n_nodes)
    heap = [(0.0, source)]
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        d, u = pop(heap)
        if done[u]:
            continue
        if u == target:
            return d
        done[u] = 1
        for i in range(first[u], first[u + 1]):
            v = to[i]
            nd = d + w[i]
            if nd < dist[v]:
                dist[v] = nd
                push(heap, (nd, v))
    return math.inf


def _scipy_length(n_nodes: int, eu: np.ndarray, ev: np.ndarray, ew: np.ndarray, source: int,
                  target: int) -> float:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    # parallel edges: keep the shortest (a COO → CSR conversion would add them up)
    order = np.lexsort((ew, ev, eu))
    eu, ev, ew = eu[order], ev[order], ew[order]
    keep = np.ones(eu.size, bool)
    keep[1:] = (eu[1:] != eu[:-1]) | (ev[1:] != ev[:-1])
    m = coo_matrix((ew[keep], (eu[keep], ev[keep])), shape=(n_nodes, n_nodes)).tocsr()
    return float(dijkstra(m, directed=True, indices=source)[target])
