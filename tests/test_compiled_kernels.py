"""The compiled engine's law kernels (fleetctl.sim.compiled.law_kernels) and its hysteresis
(fleetctl.sim.compiled.hysteresis) against the one reference in fleetctl.laws / fleetctl.graph.

The kernels are evaluated inside a numba loop compiled with the compiled engine's own options
(``fastmath={"contract"}``), as the whole-run loop inlines them: LLVM then fuses a·b + c into one
FMA (one rounding where numpy rounds twice), so the rational functions differ from numpy's in the
last bits for some arguments. Each rounding of either side is at most half an ulp, so the
difference is bounded by a few ulp; the bounds asserted here are the measured maxima rounded up
(400,000 random arguments per function; bit-equal shares in the comments). ln cosh has no
a·b + c and is bit for bit the reference's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from fleetctl.graph.hysteresis import hysteresis_reference, initial_topology, update_topology
from fleetctl.laws.flocking import log_cosh
from fleetctl.laws.potentials import FlockingAPF
from fleetctl.sim.compiled import law_kernels as lk
from fleetctl.sim.compiled.cells import candidates, carry, max_disp2
from fleetctl.sim.compiled.hysteresis import hysteresis_full, hysteresis_watched
from fleetctl.sim.compiled.jit import FM

# the loop's options, without the on-disk cache (these wrappers live in a test module)
_FM = {k: v for k, v in FM.items() if k != "cache"}
M = 400_000


def ulps(a, b) -> np.ndarray:
    """Distance between doubles in units in the last place (adjacent doubles: 1; ±0: 0)."""
    ia = np.asarray(a, float).view(np.int64)
    ib = np.asarray(b, float).view(np.int64)
    ia = np.where(ia < 0, np.int64(-(2**63)) - ia, ia)
    ib = np.where(ib < 0, np.int64(-(2**63)) - ib, ib)
    return np.abs(ia - ib)


@njit(**_FM)
def _apf(s, r, d, pm, phi_s, psi_nd, psi_1):
    for i in range(s.shape[0]):
        nf, npsi, den = lk.apf_nd(s[i], r[i], d[i], pm[i])
        phi_s[i] = nf / den
        psi_nd[i] = npsi / den
        psi_1[i] = lk.psi(s[i], r[i], d[i], pm[i])


@njit(**_FM)
def _tanh(x, out):
    for i in range(x.shape[0]):
        out[i] = lk.tanh(x[i])


@njit(**_FM)
def _leader(dp, dv, xg, inv_xs, ng, inv_vs, out):
    for i in range(dp.shape[0]):
        out[i] = lk.leader_term(dp[i], dv[i], xg[i], inv_xs[i], ng[i], inv_vs[i])


@njit(**_FM)
def _log_cosh(x, out):
    for i in range(x.shape[0]):
        out[i] = lk.log_cosh(x[i])


def test_apf_kernels_match_flocking_apf_within_a_few_ulp():
    """φ(s)/s and ψ(s) of (4.18) (apf_nd: one denominator for both; psi: numpy's formula)
    against FlockingAPF.phi_over_s and FlockingAPF.psi, on random r, d < r, ψ̂ and s from below 0
    to above r, with s = 0, d and r exactly. Measured: φ/s bit-equal for 46 %, at most 7 ulp
    (rel. 9.5e-16); ψ from apf_nd 49 %, 5 ulp; psi 82 %, 2 ulp."""
    rng = np.random.default_rng(0)
    r = rng.uniform(0.5, 20.0, M)
    d = r * rng.uniform(0.05, 0.95, M)
    pm = 10 ** rng.uniform(-2, 3, M)
    s = r * rng.uniform(-0.05, 1.05, M)
    s[:1000], s[1000:2000], s[2000:3000] = 0.0, r[1000:2000], d[2000:3000]
    phi_s, psi_nd, psi_1 = np.empty(M), np.empty(M), np.empty(M)
    _apf(s, r, d, pm, phi_s, psi_nd, psi_1)
    ref = FlockingAPF(r=r, d=d, psi_max=pm)  # elementwise over the parameter arrays
    ref_phi_s, ref_psi = ref.phi_over_s(s), ref.psi(s)
    assert np.all(np.isfinite(phi_s)) and np.all(psi_nd >= 0)
    assert np.max(ulps(phi_s, ref_phi_s)) <= 8
    assert np.max(ulps(psi_nd, ref_psi)) <= 6
    assert np.max(ulps(psi_1, ref_psi)) <= 3
    zero = ref_psi == 0  # s = d: φ = ψ = 0 exactly on both sides
    assert zero.sum() >= 1000 and np.all(psi_nd[zero] == 0) and np.all(phi_s[zero] == 0)
    # ... and the FMA is what makes them differ: most arguments agree bit for bit
    assert np.mean(phi_s == ref_phi_s) > 0.3 and np.mean(psi_1 == ref_psi) > 0.6


def test_tanh_kernel_matches_numpy_within_3_ulp():
    """The branch-free tanh against numpy.tanh (the reference of tanh_consensus and of the
    leader term) on uniform, normal and log-spaced arguments of both signs. Measured: bit-equal
    for 72 %, at most 3 ulp."""
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(-25, 25, M), rng.normal(0, 1, M),
                        10 ** rng.uniform(-300, 1.4, M) * rng.choice([-1.0, 1.0], M), [0.0, 22.0, -22.0, 40.0]])
    out = np.empty_like(x)
    _tanh(x, out)
    ref = np.tanh(x)
    assert np.max(ulps(out, ref)) <= 3
    assert np.mean(out == ref) > 0.5


def test_leader_term_matches_flocking_inputs_within_a_few_ulp():
    """c_ξ tanh(dp/ℓ_ξ) + c_ν tanh(dv/σ_v) of (4.22) against flocking_inputs' expression (which
    divides by ℓ_ξ, σ_v where the kernel multiplies by their inverses). The two terms can cancel,
    so the bound is in ulp of |c_ξ tanh(·)| + |c_ν tanh(·)|: measured at most 5."""
    rng = np.random.default_rng(2)
    dp = rng.normal(0, 3, M) * 10 ** rng.uniform(-3, 1, M)
    dv = rng.normal(0, 1, M) * 10 ** rng.uniform(-3, 1, M)
    xg, xs, ng, vs = (10 ** rng.uniform(lo, hi, M) for lo, hi in ((-2, 1), (-1, 1), (-2, 1), (-1, 1)))
    out = np.empty(M)
    _leader(dp, dv, xg, 1.0 / xs, ng, 1.0 / vs, out)
    a, b = xg * np.tanh(dp / xs), ng * np.tanh(dv / vs)  # fleetctl.laws.flocking.flocking_inputs
    err = np.abs(out - (a + b)) / np.spacing(np.abs(a) + np.abs(b))
    assert err.max() <= 6
    assert np.mean(out == a + b) > 0.3


def test_log_cosh_kernel_is_the_reference_formula_bit_for_bit_and_numpys_within_2_ulp():
    """ln cosh of the energy (4.25): the kernel is the reference's formula |x| + ln(1 + e^{−2|x|})
    − ln 2 with no a·b + c, so it is bit-identical to that formula evaluated with the C library's
    exp and log1p (Python's math), on every host. numpy's reference equals it bit for bit where
    numpy calls the C library too; on AVX-512 hosts numpy has its own exp and log1p (measured on
    an AMD EPYC, numpy 2.4: 98.7 % bit-equal, the rest 1-2 ulp of |x| + ln 2, the size of the
    terms that cancel for small x)."""
    import math

    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-30, 30, M), rng.normal(0, 1, M), 10 ** rng.uniform(-300, 2.5, M),
                        -(10 ** rng.uniform(-300, 2.5, M)), [0.0, 1e308, -1e308]])
    out = np.empty_like(x)
    _log_cosh(x, out)
    ln2 = math.log(2.0)
    libm = np.array([abs(v) + math.log1p(math.exp(-2.0 * abs(v))) - ln2 for v in x.tolist()])
    assert np.array_equal(out, libm)
    with np.errstate(over="ignore"):  # exp(-2|x|) of |x| = 1e308 underflows through an overflow
        ref = log_cosh(x)
    err = np.abs(out - ref) / np.spacing(np.abs(x) + ln2)
    assert err.max() <= 2
    assert np.mean(out == ref) > 0.95


# ---- Definition 3.2: the compiled hysteresis along random walks, as the loop runs it

def _walk(rng, N, dim, steps):
    """Positions (steps + 1, N, dim) [m] of a random walk around a box where a sensing radius
    of 2 m gives a few neighbours each; every 25 steps one agent jumps by 1 m (neighbour-list
    rebuilds), and the fleet breathes so that links break and form; the steps are small enough
    that most hysteresis passes only visit the watch list."""
    side = 1.3 * N ** (1 / dim)
    P = np.empty((steps + 1, N, dim))
    P[0] = rng.uniform(0, side, (N, dim))
    c = P[0].mean(axis=0)
    for k in range(steps):
        q = P[k] + rng.normal(0, 0.006, (N, dim))
        q = c + (q - c) * (1 + 0.004 * math.sin(k / 15))
        if k % 25 == 24:
            q[rng.integers(N)] += rng.normal(0, 1.0, dim)
        P[k + 1] = q
    return P


def _pairs(nb):
    return {(min(a, b), max(a, b)) for a, b in zip(nb.src.tolist(), nb.dst.tolist())}


def _near_threshold(P, pairs, thresholds):
    """True when every pair's distance is within 1 ulp of one of the thresholds (where the
    compiled test s² < r² and the reference's ‖p_ab‖ < r may disagree)."""
    for a, b in pairs:
        dab = float(np.linalg.norm(P[a] - P[b]))
        if not any(abs(dab - t) <= np.spacing(t) for t in thresholds):
            return False
    return True


@pytest.mark.parametrize("dim,eps", [(2, 0.1), (2, 0.6), (3, 0.3)])
def test_compiled_hysteresis_follows_the_reference_along_random_walks(dim, eps):
    """The loop's scheme (cell-grid candidates within r + skin, rebuilt with carried memberships
    when an agent moved skin/2; a full pass after moving margin/2, the watch list in between)
    gives the edge sets of fleetctl.graph.hysteresis.update_topology and of the all-pairs
    hysteresis_reference at every step, except pairs within 1 ulp of r or r − ε."""
    rng = np.random.default_rng(10 + dim)
    N, steps, r, skin = 30, 400, 2.0, 0.2
    dims = (0,) * dim
    margin = 0.5 * skin
    P = _walk(rng, N, dim, steps)
    Y = np.zeros((N, 2 * dim))
    Y[:, :dim] = P[0]
    ca, cb = candidates(Y, r + skin, dims)
    C = ca.shape[0]
    on = np.zeros(C, dtype=np.int8)
    chg, S2, watch = np.empty(C, dtype=np.int64), np.empty(C), np.empty(C, dtype=np.int64)
    _, _, mn, nw = hysteresis_full(Y, ca, cb, on, C, r, 0.0, chg, S2, watch, margin, np.inf, dims)
    min_pair = math.sqrt(mn)
    ref = initial_topology(P[0], r, eps)
    slow = hysteresis_reference(None, P[0], r, eps)
    Pref, Pw, full = Y.copy(), Y.copy(), True
    switches = rebuilds = watched = excused = 0
    prev = None
    for k in range(steps + 1):
        if k:
            Y[:, :dim] = P[k]
            dref, dw = max_disp2(Y, Pref, Pw, dims)
            rebuilt = dref > (0.5 * skin) ** 2
            full = full or rebuilt or dw >= (0.5 * margin) ** 2
            if rebuilt:
                na, nb_ = candidates(Y, r + skin, dims)
                on = carry(ca, cb, on, na, nb_, N)
                ca, cb = na, nb_
                C = ca.shape[0]
                chg, S2, watch = np.empty(C, dtype=np.int64), np.empty(C), np.empty(C, dtype=np.int64)
                Pref[:] = Y
                rebuilds += 1
            if full:
                _, _, mn, nw = hysteresis_full(Y, ca, cb, on, C, r, eps, chg, S2, watch, margin, min_pair, dims)
                Pw[:] = Y
                full = False
            else:
                _, _, mn = hysteresis_watched(Y, ca, cb, on, watch, nw, r, eps, chg, dims)
                watched += 1
            min_pair = min(min_pair, math.sqrt(mn))  # the watch list keeps pairs near the minimum
            ref = update_topology(ref, P[k])
            slow = hysteresis_reference(slow, P[k], r, eps)
        got = {(int(a), int(b)) for a, b, o in zip(ca, cb, on) if o}
        want = _pairs(ref.neighbours)
        assert want == {(min(a, b), max(a, b)) for a, b in slow}
        if got != want:  # only a tie at a threshold, decided differently by s² < r² and s < r
            assert _near_threshold(P[k], got ^ want, (r, r - eps)), (k, got ^ want)
            excused += 1
            pos = {(int(a), int(b)): q for q, (a, b) in enumerate(zip(ca, cb))}
            for pr in got ^ want:
                on[pos[pr]] = pr in want
        switches += prev is not None and got != prev
        prev = got
    assert switches >= 10 and rebuilds >= 3 and watched >= 10, (switches, rebuilds, watched)
    assert excused <= 2
