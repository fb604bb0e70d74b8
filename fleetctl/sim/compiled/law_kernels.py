"""The compiled simulator's own scalar kernels of the flocking law: fast paths of the numpy
reference in :mod:`fleetctl.laws`, one function per reference function.

- :func:`apf_nd`, :func:`psi`: the APF (4.18), references ``FlockingAPF.phi_over_s`` and
  ``FlockingAPF.psi`` (fleetctl/laws/potentials.py);
- :func:`tanh`, :func:`tanh_nd`, :func:`tanh_nd_small`: the tanh of the velocity consensus ϑ
  (4.4) and of ν_i0 (4.21), reference ``numpy.tanh`` as ``tanh_consensus`` and
  ``flocking_pair_sum`` use it (fleetctl/laws/flocking.py);
- :func:`leader_term`: the h_i (ξ_i0 + ν_i0) term of (4.22), reference ``flocking_inputs``;
- :func:`log_cosh`: the leader potential of the energy (4.25), reference ``log_cosh`` as
  ``flocking_energy`` uses it.

They are fast, not bit-identical: the tanh is a branch-free rational within 3 ulp of numpy's,
φ(s)/s and ψ(s) share one denominator (one division per pair), the leader term multiplies by
1/ℓ_ξ and 1/σ_v instead of dividing, and the kernels' FMA contraction
(:mod:`fleetctl.sim.compiled.jit`) rounds a·b + c once where numpy rounds twice, so even
:func:`psi`, numpy's formula, differs from ``FlockingAPF.psi`` in the last bit for some
arguments (:func:`log_cosh` has no a·b + c: it is the reference's formula with the C library's
exp and log1p, bit for bit, which numpy's reference matches where numpy calls the C library too;
numpy's own AVX-512 exp and log1p differ from it by up to 2 ulp of |x| + ln 2).
tests/test_compiled_kernels.py compares each with its reference on random arguments: φ/s within
8 ulp, ψ within 6 (apf_nd) and 3 (psi), tanh within 3, the leader term within 6 ulp of the sum of
its two terms' magnitudes, ln cosh within 2 ulp of |x| + ln 2 (and exact against the formula). The loop's summary agrees with ``fleetctl sim`` to round-off, not bit
for bit. The collision indicator σ_i (4.19) is not
computed: the loop reports the minimum pair distance, whose positivity σ_i > 0 indicates.

Every function is scalar (float64 in, float64 out) and inlined into its caller (numba-IR
inlining), so the per-pair loop that calls them vectorises. Units: s, d, r [m]; velocities [m/s];
ψ̂ = psi_max is ψ(0) = ψ(r).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fleetctl.sim.compiled.jit import INL
from fleetctl.sim.compiled.vector import f64_from_bits


@njit(**INL)
def tanh_nd(x):
    """tanh(x) as (numerator, denominator), branch-free so that a loop of it vectorises and
    several quotients can share one division.

    tanh x = (1 − e)/(1 + e), e = e^{−2x} = 2^m e^ρ (x clamped to ±22, where tanh is ±1 in
    double precision; m = round(−2x/ln 2), ρ the reduced argument, |ρ| ≤ ln2/2). Cephes's exp
    writes e^ρ = B/A with A = Q(ρ²) − ρP(ρ²), B = Q(ρ²) + ρP(ρ²), so, with s = 2^m,
    tanh x = ((1 − s)Q − (1 + s)ρP) / ((1 + s)Q − (1 − s)ρP). For |x| < 0.17 (m = 0) the
    numerator is exactly −2ρP, so small arguments keep full relative precision. Within 3 ulp
    of numpy's tanh everywhere (tests/test_sweep_compiled.py, tests/test_compiled_kernels.py).
    """
    y = -2.0 * min(max(x, -22.0), 22.0)
    m = math.floor(y * 1.4426950408889634 + 0.5)
    rho = (y - m * 6.93145751953125e-1) - m * 1.42860682030941723212e-6
    rr = rho * rho
    pe = rho * ((1.26177193074810590878e-4 * rr + 3.02994407707441961300e-2) * rr + 9.99999999999999999910e-1)
    qe = ((3.00198505138664455042e-6 * rr + 2.52448340349684104192e-3) * rr + 2.27265548208155028766e-1) * rr + 2.0
    s = f64_from_bits((np.int64(m) + 1023) << 52)
    return (1.0 - s) * qe - (1.0 + s) * pe, (1.0 + s) * qe - (1.0 - s) * pe


@njit(**INL)
def tanh(x):
    """tanh(x) within 3 ulp of numpy's (see :func:`tanh_nd`)."""
    a, b = tanh_nd(x)
    return a / b


@njit(**INL)
def tanh_nd_small(x):
    """tanh(x) for |x| < 0.625 as (numerator, denominator): Cephes's rational x + x s P(s)/Q(s),
    s = x² (a third of the work of :func:`tanh_nd`)."""
    s = x * x
    P = (-9.64399179425052238628e-1 * s - 9.92877231001918586564e1) * s - 1.61468768441708447952e3
    Q = ((s + 1.12811678491632931402e2) * s + 2.23548839060100448583e3) * s + 4.84406305325125486048e3
    return x * Q + x * s * P, Q


@njit(**INL)
def apf_nd(s, r, d, psi_max):
    """The APF of (4.18) at distance s [m] (saturated into [0, r]) as two numerators over one
    denominator: returns (nf, nψ, den) with φ(s)/max(s, 1e-12) = nf/den and ψ(s) = nψ/den,
    den = g²·max(s, 1e-12), g = r(r − s)s + (d − s)²."""
    t = min(max(s, 0.0), r)
    e = d - t
    g = r * (r - t) * t + e * e
    gs = g * max(s, 1e-12)
    return -psi_max * r * e * (2.0 * t * (r - t) + e * (r - 2.0 * t)), psi_max * e * e * gs, g * gs


@njit(**INL)
def psi(s, r, d, psi_max):
    """The APF ψ of (4.18) at distance s [m], s saturated into [0, r]."""
    t = min(max(s, 0.0), r)
    f = (d - t) * (d - t)
    return psi_max * f / (r * (r - t) * t + f)


@njit(**INL)
def leader_term(dp, dv, xg, inv_xs, ng, inv_vs):
    """One component of ξ_i0 + ν_i0 of (4.22): c_ξ tanh(dp/ℓ_ξ) + c_ν tanh(dv/σ_v) for
    dp = (p_i − p_0)_c [m], dv = (v_i − v_0)_c [m/s]; xg = c_ξ, ng = c_ν [N], inv_xs = 1/ℓ_ξ
    [1/m], inv_vs = 1/σ_v [s/m]. The input is −h_i times it."""
    return xg * tanh(dp * inv_xs) + ng * tanh(dv * inv_vs)


@njit(**INL)
def log_cosh(x):
    """ln cosh(x), overflow-free: |x| + ln(1 + e^{−2|x|}) − ln 2 (the leader potential of (4.25)
    is c_ξ ℓ_ξ Σ_c ln cosh((p_i − p_0)_c/ℓ_ξ))."""
    a = abs(x)
    return a + math.log1p(math.exp(-2.0 * a)) - math.log(2.0)
