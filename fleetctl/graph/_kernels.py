"""Compiled kernels (numba, ``cache=True``) for the hysteresis update (Definition 3.2).

Each kernel is a fused loop over the edge list doing exactly what the numpy reference in
:mod:`fleetctl.laws.flocking` / :mod:`fleetctl.graph.hysteresis` does (tests assert equality). The Controller uses them for large fleets; the numpy versions are the reference. Shapes as in the references: p, v (N, n); src, dst (E,) int64.
"""

from __future__ import annotations

import math

import numpy as np

from numba import njit


@njit(cache=True)
def max_sq_displacement(p, p_ref):
    """max_i ‖(p_i − p_ref_i) − c‖² with c the mean displacement; (N, n) -> float."""
    N, n = p.shape
    c = np.zeros(n)
    for i in range(N):
        for k in range(n):
            c[k] += p[i, k] - p_ref[i, k]
    for k in range(n):
        c[k] /= max(N, 1)
    best = 0.0
    for i in range(N):
        s = 0.0
        for k in range(n):
            dx = p[i, k] - p_ref[i, k] - c[k]
            s += dx * dx
        if s > best:
            best = s
    return best


@njit(cache=True)
def hysteresis_common_kernel(p, a, b, on, r, eps, new_on):
    """Definition 3.2 on candidate pairs (a, b) with a common radius r: new_on[k] =
    (d_k < r) if on[k] else (d_k < r − ε). Returns the number of flags that changed."""
    n = p.shape[1]
    changed = 0
    r_add = r - eps
    for k in range(a.shape[0]):
        i = a[k]
        j = b[k]
        s2 = 0.0
        for c in range(n):
            dx = p[i, c] - p[j, c]
            s2 += dx * dx
        d = math.sqrt(s2)
        x = d < r if on[k] else d < r_add
        new_on[k] = x
        if x != on[k]:
            changed += 1
    return changed
