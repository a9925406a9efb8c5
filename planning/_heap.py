"""A 4-ary min-heap on parallel numpy arrays, for the numba search kernels.

References: J. W. J. Williams, "Algorithm 232: Heapsort", CACM 7(6), 1964 (binary heap);
D. B. Johnson, "Priority queues with update and finding minimum spanning trees", IPL 4(3),
1975 (d-ary heaps: children of i are d*i+1 .. d*i+d, parent of i is (i-1) // d).  Each entry is
(key, tie, value); entries are ordered by key, then by tie (smaller first).  The arrays grow by
doubling, so the push returns them.  Stale entries are skipped by the callers (lazy deletion).

:func:`walk_parents` turns a search's parent array into the node path, for every kernel.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def heap_new(capacity: int):
    cap = max(capacity, 16)
    return np.empty(cap, np.float64), np.empty(cap, np.float64), np.empty(cap, np.int64)


@njit(cache=True, inline="always")
def heap_push(keys, ties, vals, size, key, tie, val):
    if size == keys.shape[0]:
        cap = 2 * keys.shape[0]
        nk = np.empty(cap, np.float64)
        nt = np.empty(cap, np.float64)
        nv = np.empty(cap, np.int64)
        nk[:size] = keys[:size]
        nt[:size] = ties[:size]
        nv[:size] = vals[:size]
        keys, ties, vals = nk, nt, nv
    i = size
    while i > 0:
        p = (i - 1) >> 2
        if keys[p] < key or (keys[p] == key and ties[p] <= tie):
            break
        keys[i] = keys[p]
        ties[i] = ties[p]
        vals[i] = vals[p]
        i = p
    keys[i] = key
    ties[i] = tie
    vals[i] = val
    return keys, ties, vals, size + 1


@njit(cache=True, inline="always")
def heap_pop(keys, ties, vals, size):
    """Remove the smallest entry; returns (value, key, new_size).  ``size`` must be > 0."""
    top_v = vals[0]
    top_k = keys[0]
    size -= 1
    if size > 0:
        k = keys[size]
        t = ties[size]
        v = vals[size]
        i = 0
        while True:
            c = 4 * i + 1
            if c >= size:
                break
            for q in range(c + 1, min(c + 4, size)):
                if keys[q] < keys[c] or (keys[q] == keys[c] and ties[q] < ties[c]):
                    c = q
            if keys[c] < k or (keys[c] == k and ties[c] < t):
                keys[i] = keys[c]
                ties[i] = ties[c]
                vals[i] = vals[c]
                i = c
            else:
                break
        keys[i] = k
        ties[i] = t
        vals[i] = v
    return top_v, top_k, size


@njit(cache=True)
def walk_parents(parent, start, goal):
    """Node ids from ``start`` to ``goal`` along ``parent`` (``parent[v]`` = predecessor of v)."""
    count = 1
    v = goal
    while v != start:
        v = parent[v]
        count += 1
    path = np.empty(count, np.int64)
    v = goal
    for k in range(count - 1, -1, -1):
        path[k] = v
        v = parent[v]
    return path
