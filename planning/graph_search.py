"""A* on a weighted undirected graph stored as CSR arrays (compiled with numba).

Reference: Hart, Nilsson & Raphael 1968.  Nodes have 2-D positions; an edge weight is the
Euclidean length of the straight edge, so the straight-line distance to the goal is an
admissible, consistent heuristic and the first pop of the goal is a shortest path.  Used for the
PRM roadmap.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from stereopath.planning._heap import heap_new, heap_pop, heap_push, walk_parents


@njit(cache=True)
def astar_csr(indptr, indices, weights, xy, start, goal):
    """Returns (node path from start to goal or empty, cost, expansions)."""
    n = indptr.shape[0] - 1
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    keys, ties, vals = heap_new(64)
    size = 0
    gx = xy[goal, 0]
    gy = xy[goal, 1]
    g[start] = 0.0
    keys, ties, vals, size = heap_push(keys, ties, vals, size, math.hypot(xy[start, 0] - gx, xy[start, 1] - gy),
                                       0.0, start)
    expansions = 0
    found = False
    while size > 0:
        u, _, size = heap_pop(keys, ties, vals, size)
        if closed[u]:
            continue
        closed[u] = True
        expansions += 1
        if u == goal:
            found = True
            break
        for e in range(indptr[u], indptr[u + 1]):
            v = indices[e]
            if closed[v]:
                continue
            ng = g[u] + weights[e]
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                h = math.hypot(xy[v, 0] - gx, xy[v, 1] - gy)
                keys, ties, vals, size = heap_push(keys, ties, vals, size, ng + h, -ng, v)
    if not found:
        return np.zeros(0, np.int64), np.inf, expansions
    return walk_parents(parent, start, goal), g[goal], expansions


def edges_to_csr(n_nodes: int, edges: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undirected edge list (E, 2) -> CSR (indptr, indices, weights) with both directions."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    ww = np.concatenate([w, w])
    order = np.lexsort((dst, src))  # deterministic: by source, then destination
    src, dst, ww = src[order], dst[order], ww[order]
    indptr = np.zeros(n_nodes + 1, dtype=np.int64)
    np.add.at(indptr, src + 1, 1)
    np.cumsum(indptr, out=indptr)
    return indptr, np.ascontiguousarray(dst), np.ascontiguousarray(ww)
