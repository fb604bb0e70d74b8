"""Compiled per-edge kernels (numba, ``cache=True``) for the hot paths of the flocking law.

Each kernel is a fused loop over the edge list doing what the numpy reference in
:mod:`fleetctl.laws.flocking` / :mod:`fleetctl.laws.potentials` does. The Controller uses them
for large fleets; the numpy versions are the reference. Shapes as in the references: p, v (N, n);
src, dst (E,) int64.

Bits (tests/test_laws_kernels.py): φ of (4.18) (:func:`_flocking_phi`) is bit for bit
:meth:`~fleetctl.laws.potentials.FlockingAPF.phi`; each per-edge term of (4.4) is bit for bit the
reference's in 1-D and 2-D, and in 3-D given the same distance (numpy's ``einsum`` adds three
squares in the order (x² + z²) + y², this loop in order x² + y² + z²); sums over several edges per
agent are taken in another order (the antisymmetric kernel visits each pair once), so whole
inputs agree to round-off, not bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from numba import njit


@njit(cache=True)
def _flocking_phi(s, r, d, psi_max):
    # FlockingAPF.phi (4.18), s saturated into [0, r]
    if s < 0.0:
        s = 0.0
    elif s > r:
        s = r
    f = (d - s) * (d - s)
    g = r * (r - s) * s + f
    return -psi_max * r * (d - s) * (2.0 * s * (r - s) + (d - s) * (r - 2.0 * s)) / (g * g)


@njit(cache=True, inline="always")
def _apf_coeff(p, i, j, r, d, psi_max):
    """φ(s)/max(s, 1e-12) for s = ‖p_i − p_j‖ (the APF part of the pair term of (4.4))."""
    s2 = 0.0
    for c in range(p.shape[1]):
        dx = p[i, c] - p[j, c]
        s2 += dx * dx
    s = math.sqrt(s2)
    return _flocking_phi(s, r, d, psi_max) / max(s, 1e-12)


@njit(cache=True)
def velocity_diff_kernel(v, src, dst, n_edges, scale, out):
    """out[k] = (v[dst[k]] − v[src[k]]) / σ_v for k < n_edges (then np.tanh runs vectorised on
    it: numba's scalar tanh is a slow libm call). A division, as the reference does, not a
    multiplication by 1/σ_v, so the per-edge values are the reference's bits."""
    n = v.shape[1]
    for k in range(n_edges):
        i = dst[k]
        j = src[k]
        for c in range(n):
            out[k, c] = (v[i, c] - v[j, c]) / scale
    return out


@njit(cache=True)
def flocking_pair_sum_kernel(p, th, src, dst, r, d, psi_max, vel_gain, out):
    """out[i] = Σ_{k: dst[k]=i} (φ(s_k)/s_k · p_ij + c_v th[k]), s_k = ‖p_ij‖ (4.4), with
    th[k] = tanh(v_ij/σ_v) (E, n) precomputed."""
    n = p.shape[1]
    for i in range(out.shape[0]):
        for c in range(n):
            out[i, c] = 0.0
    for k in range(src.shape[0]):
        i = dst[k]
        j = src[k]
        f = _apf_coeff(p, i, j, r, d, psi_max)
        for c in range(n):
            out[i, c] += f * (p[i, c] - p[j, c]) + vel_gain * th[k, c]
    return out


@njit(cache=True)
def flocking_pair_sum_symmetric_kernel(p, th, src, dst, n_pairs, r, d, psi_max, vel_gain, out):
    """Same sum as :func:`flocking_pair_sum_kernel` for an undirected edge list whose first
    ``n_pairs`` edges are one direction of each pair and the rest their reverses (the layout
    :mod:`fleetctl.graph.hysteresis` builds for a common radius); th (n_pairs, n). The per-pair
    term is antisymmetric (p_ji = −p_ij, v_ji = −v_ij, φ and ‖·‖ even, tanh odd), so each pair is
    evaluated once, added to i and subtracted from j."""
    n = p.shape[1]
    for i in range(out.shape[0]):
        for c in range(n):
            out[i, c] = 0.0
    for k in range(n_pairs):
        i = dst[k]
        j = src[k]
        f = _apf_coeff(p, i, j, r, d, psi_max)
        for c in range(n):
            g = f * (p[i, c] - p[j, c]) + vel_gain * th[k, c]
            out[i, c] += g
            out[j, c] -= g
    return out


def flocking_pair_sum_fast(p, v, src, dst, n_pairs, apf, vel_gain, vel_scale):
    """Σ_{j∈N_i} (∇ψ + ϑ(v_ij)) (N, n) with the compiled kernels; ``n_pairs`` from
    :attr:`fleetctl.graph.hysteresis.Topology.n_pairs` (None for a general edge list)."""
    m = src.shape[0] if n_pairs is None else n_pairs
    th = np.empty((m, p.shape[1]))
    velocity_diff_kernel(v, src, dst, m, float(vel_scale), th)
    np.tanh(th, out=th)
    out = np.empty_like(p)
    if n_pairs is None:
        flocking_pair_sum_kernel(p, th, src, dst, apf.r, apf.d, apf.psi_max, vel_gain, out)
    else:
        flocking_pair_sum_symmetric_kernel(p, th, src, dst, n_pairs, apf.r, apf.d, apf.psi_max, vel_gain, out)
    return out
