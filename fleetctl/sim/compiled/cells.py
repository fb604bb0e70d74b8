"""Neighbour candidates of the compiled simulator: the Verlet list, built on a cell grid.

The list holds every unordered pair (a < b) closer than r + skin (skin = 0.1 r by default),
sorted by (a, b). :mod:`fleetctl.sim.compiled.loop` rebuilds it when an agent has moved more
than skin/2 since the last build (:func:`max_disp2`), so every pair closer than the sensing
radius r is always a candidate and the hysteresis of Definition 3.2
(:mod:`fleetctl.sim.compiled.hysteresis`) is exact; :func:`carry` keeps each pair's on/off
state across a rebuild.

Shapes and units: Y (N, 2n) float64, agent rows [p_i | v_i] (positions [m] in Y[:, :n]);
cs = r + skin [m]; candidate lists ca, cb (C,) int64; on (C,) int8 (1 = an edge of G(p)).
The fleet's dimension n arrives as the length of the tuple ``dims`` (a compile-time constant).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fleetctl.sim.compiled.jit import FM, INL


@njit(**INL)
def dist2(Y, a, b, dims):
    """‖p_a − p_b‖² from the positions Y[:, :n]."""
    s2 = 0.0
    for c in range(len(dims)):
        dx = Y[a, c] - Y[b, c]
        s2 += dx * dx
    return s2


@njit(**FM)
def _lower_bound(sk, key):
    lo = 0
    hi = sk.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if sk[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(**FM)
def candidates(Y, cs, dims):
    """Unordered pairs (a < b) closer than cs, sorted by (a, b), from the positions Y[:, :n].

    Cell grid of side cs, cell keys row-major (last dimension fastest), so the three cells
    adjacent along the last dimension are one run of keys; each agent scans the 3^(n-1) runs
    around its own cell. Agents are sorted by key with a counting sort over a dense table of
    cells when the grid has at most 4N + 1024 cells, else by argsort with binary searches for the
    runs (a fleet spread far apart). Each agent's partners are then sorted by index.
    """
    n = len(dims)
    N = Y.shape[0]
    lo = np.empty(n)
    hi = np.empty(n)
    for c in range(n):
        a_ = np.inf
        b_ = -np.inf
        for i in range(N):
            a_ = min(a_, Y[i, c])
            b_ = max(b_, Y[i, c])
        lo[c] = a_
        hi[c] = b_
    stride = np.empty(n, dtype=np.int64)
    ncell = 1.0
    for c in range(n - 1, -1, -1):
        stride[c] = int(ncell)
        ncell *= math.floor((hi[c] - lo[c]) / cs) + 3.0
    dense = ncell <= 4.0 * N + 1024.0
    if not dense:
        for c in range(n - 1, -1, -1):
            stride[c] = 2097152 ** (n - 1 - c)
    keys = np.empty(N, dtype=np.int64)
    for i in range(N):
        key = 0
        for c in range(n):
            key += (int(math.floor((Y[i, c] - lo[c]) / cs)) + 1) * stride[c]
        keys[i] = key
    if dense:
        nc = int(ncell)
        start = np.zeros(nc + 1, dtype=np.int64)
        for i in range(N):
            start[keys[i] + 1] += 1
        for j in range(nc):
            start[j + 1] += start[j]
        fill = start[:nc].copy()
        order = np.empty(N, dtype=np.int64)
        for i in range(N):
            order[fill[keys[i]]] = i
            fill[keys[i]] += 1
        sk = keys  # unused on this path
    else:
        order = np.argsort(keys)
        sk = keys[order]
        start = np.zeros(1, dtype=np.int64)  # unused on this path
    cap = 8 * N + 16
    A = np.empty(cap, dtype=np.int64)
    B = np.empty(cap, dtype=np.int64)
    m = 0
    cs2 = cs * cs
    nrow = 3 ** (n - 1)
    for i in range(N):
        for o in range(nrow):
            q = o
            key = keys[i]
            for c in range(n - 1):
                key += ((q % 3) - 1) * stride[c]
                q //= 3
            if dense:
                k = start[key - 1]
                k_end = start[key + 2]
            else:
                k = _lower_bound(sk, key - 1)
                k_end = _lower_bound(sk, key + 2)
            if m + (k_end - k) > cap:
                cap = 2 * (m + (k_end - k)) + 16
                A2 = np.empty(cap, dtype=np.int64)
                B2 = np.empty(cap, dtype=np.int64)
                A2[:m] = A[:m]
                B2[:m] = B[:m]
                A = A2
                B = B2
            for kk in range(k, k_end):
                j = order[kk]
                s2 = dist2(Y, i, j, dims)
                A[m] = i
                B[m] = j
                m += (j > i) & (s2 < cs2)
    # A is non-decreasing (agents were visited in index order): sort each group by second agent
    first = 0
    for x in range(1, m + 1):
        if x == m or A[x] != A[first]:
            for z in range(first + 1, x):
                bj = B[z]
                y = z - 1
                while y >= first and B[y] > bj:
                    B[y + 1] = B[y]
                    y -= 1
                B[y + 1] = bj
            first = x
    return A[:m].copy(), B[:m].copy()


@njit(**FM)
def carry(ca, cb, on, na, nb, N):
    """Membership of the new candidate list (na, nb) carried over from (ca, cb, on); both lists
    are sorted by (a, b)."""
    non = np.zeros(na.shape[0], dtype=np.int8)
    C = ca.shape[0]
    q = 0
    for j in range(na.shape[0]):
        key = na[j] * N + nb[j]
        while q < C and ca[q] * N + cb[q] < key:
            q += 1
        if q < C and ca[q] * N + cb[q] == key:
            non[j] = on[q]
    return non


@njit(**FM)
def max_disp2(Y, P1, P2, dims):
    """(max_i ‖p_i − P1_i‖², max_i ‖p_i − P2_i‖²) in one pass."""
    n = len(dims)
    m1 = 0.0
    m2 = 0.0
    for i in range(Y.shape[0]):
        s1 = 0.0
        s2 = 0.0
        for c in range(n):
            dx = Y[i, c] - P1[i, c]
            s1 += dx * dx
            dx = Y[i, c] - P2[i, c]
            s2 += dx * dx
        m1 = max(m1, s1)
        m2 = max(m2, s2)
    return m1, m2
