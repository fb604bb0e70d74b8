"""The neighbourhood hysteresis of Definition 3.2 over the candidate list, and the on-pair
list the forces run over.

Definition 3.2: an edge (a, b) of G(p) is dropped when ‖p_ab‖ ≥ r and added when
‖p_ab‖ < r − ε (ε the mission's ``hysteresis``); in between a pair keeps its state.
:func:`hysteresis_full` applies it to every candidate of :mod:`fleetctl.sim.compiled.cells` and
builds a watch list; until an agent has moved margin/2 (margin = skin/2) since that check, only
the watched candidates can switch or set a new minimum pair distance, so the steps in between
run :func:`hysteresis_watched` over those alone. Every pair closer than r is a candidate, so the
result is the one the reference's hysteresis (fleetctl.graph.hysteresis) gives on the same
positions (tests/test_compiled_kernels.py follows both along random walks; they could differ only
for a pair within 1 ulp of r or r − ε, where s² < r² and the reference's s < r may round apart).

The on-pairs are kept as a list ea, eb (ne,) int64 sorted by (a, b) with their weights EW (ne,)
= (ω_a κ_a + ω_b κ_b)/2 (each pair's share of the energy (4.9), 1 with the laws' gains);
:func:`compact` builds it from the candidates, :func:`edit_pairs` applies a step's switches to it,
:func:`connected` tests G(p) for connectivity.

Shapes and units: Y (N, 2n) float64, positions [m] in Y[:, :n]; candidates ca, cb (C,) int64,
on (C,) int8; r, ε, margin [m]; squared distances [m²]. n = len(dims).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fleetctl.sim.compiled.cells import dist2
from fleetctl.sim.compiled.jit import FM, INL


@njit(**INL)
def _switch(on, k, s2, r2, re2):
    """Definition 3.2 for candidate k at squared distance s2: an on-pair switches off at
    distance ≥ r, an off-pair on below r − ε (r2 = r², re2 = (r − ε)²); ``on`` holds 1/0.
    Returns (removed, added) as 0/1, branch-free."""
    was = on[k]
    now = np.int8(s2 < (r2 if was else re2))
    on[k] = now
    return np.int64(was > now), np.int64(now > was)


@njit(**FM)
def hysteresis_full(Y, ca, cb, on, C, r, eps, chg, S2, watch, margin, min_pair, dims):
    """Definition 3.2 (:func:`_switch`) over all C candidates at positions Y[:, :n] (the indices
    of the pairs that switched go to chg[:removed + added], their squared distances to S2), then
    the watch list: the candidates within
    ``margin`` of a threshold (r for an on-pair, r − ε for an off-pair) or of the smallest
    distance so far. Until every agent has moved less than margin/2 since this check, no other
    candidate can switch or set a new minimum (a distance changes by at most the sum of the two
    displacements), so :func:`hysteresis_watched` only visits the watch list. Returns (removed,
    added, smallest squared distance, watch-list length)."""
    r2 = r * r
    re2 = (r - eps) * (r - eps) if r > eps else -1.0
    rem = 0
    add = 0
    mn = np.inf
    for k in range(C):
        s2 = dist2(Y, ca[k], cb[k], dims)
        S2[k] = s2
        mn = min(mn, s2)
        chg[rem + add] = k
        dr, da = _switch(on, k, s2, r2, re2)
        rem += dr
        add += da
    lo_on = (r - margin) * (r - margin) if r > margin else -1.0
    hi_off = (r - eps + margin) * (r - eps + margin)
    mp = min(min_pair, math.sqrt(mn)) + margin
    hi_min = mp * mp
    nw = 0
    for k in range(C):
        s2 = S2[k]
        watch[nw] = k
        nw += (s2 > lo_on if on[k] else s2 < hi_off) or s2 < hi_min
    return rem, add, mn, nw


@njit(**FM)
def hysteresis_watched(Y, ca, cb, on, watch, nw, r, eps, chg, dims):
    """Definition 3.2 over the watched candidates watch[:nw] only (see
    :func:`hysteresis_full`)."""
    r2 = r * r
    re2 = (r - eps) * (r - eps) if r > eps else -1.0
    rem = 0
    add = 0
    mn = np.inf
    for w in range(nw):
        k = watch[w]
        s2 = dist2(Y, ca[k], cb[k], dims)
        mn = min(mn, s2)
        chg[rem + add] = k
        dr, da = _switch(on, k, s2, r2, re2)
        rem += dr
        add += da
    return rem, add, mn


@njit(**FM)
def compact(ca, cb, on, C, W, ea, eb, EW, cpos):
    """The on-pairs of the candidate list into ea, eb, EW (branch-free); cpos[k] = the number of
    on-pairs before candidate k (its position in the compacted list). Returns their count."""
    ne = 0
    for k in range(C):
        cpos[k] = ne
        ea[ne] = ca[k]
        eb[ne] = cb[k]
        EW[ne] = W[k]
        ne += on[k]
    return ne


@njit(**FM)
def edit_pairs(ca, cb, on, W, chg, nchg, C, ea, eb, EW, ne, oa, ob, oW, cpos):
    """The on-pair list after a switch, by copying the runs of the old list (ea, eb, EW; ne
    pairs) between the switched candidates chg[:nchg] (increasing; ``on`` already updated) into
    oa, ob, oW, inserting the pairs switched on and dropping those switched off; cpos is updated
    to the new lists. Returns the new count."""
    src = 0
    dst = 0
    for q in range(nchg):
        k = chg[q]
        m = cpos[k] - src
        oa[dst:dst + m] = ea[src:src + m]
        ob[dst:dst + m] = eb[src:src + m]
        oW[dst:dst + m] = EW[src:src + m]
        dst += m
        src += m
        if on[k]:  # switched on: insert
            oa[dst] = ca[k]
            ob[dst] = cb[k]
            oW[dst] = W[k]
            dst += 1
        else:  # switched off: old[src] is this pair
            src += 1
    m = ne - src
    oa[dst:dst + m] = ea[src:src + m]
    ob[dst:dst + m] = eb[src:src + m]
    oW[dst:dst + m] = EW[src:src + m]
    delta = 0
    for q in range(nchg):  # candidates after each switch shift by the switches before them
        delta += 1 if on[chg[q]] else -1
        hi = chg[q + 1] + 1 if q + 1 < nchg else C
        for k in range(chg[q] + 1, hi):
            cpos[k] += delta
    return dst + m


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def connected(N, ea, eb, ne):
    parent = np.arange(N)
    comps = N
    for k in range(ne):
        x = _find(parent, ea[k])
        y = _find(parent, eb[k])
        if x != y:
            parent[x] = y
            comps -= 1
    return comps <= 1
