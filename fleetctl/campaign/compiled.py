"""Compiled whole-run simulator for the bidirectional flocking laws (4.4)/(4.22): the campaign's
fast path.

``fleetctl sim`` (:func:`fleetctl.sim.simulate`) is the reference: it calls the law through the
Controller at every Runge-Kutta stage and records trajectories, which costs milliseconds of Python
per step at any fleet size. A campaign needs only each trial's summary, so this module runs the
*same* closed loop (same κ_i, ω_i, APF (4.18), tanh consensus, leader terms, hysteresis process of
Definition 3.2, RK4 with the topology held per step, the last-guard clamp, the energy (4.9)/(4.25)
and the summary definitions of :mod:`fleetctl.sim.core`) inside one numba-compiled loop, taking
its parameters from the mission's Controller (no second design of gains). Tests assert it agrees
with ``simulate`` on random missions to round-off (summation order differs, so not bit for bit).

Covered: law ``flocking`` with a common sensing radius, with or without a virtual leader (the
leader's position and velocity are tabulated from ``ctrl.leader(t)`` at the RK4 stage times), in
1-3 dimensions, without obstacles. :func:`supports` says whether a mission is covered; other
missions run through ``simulate``.

Neighbour search: a Verlet list of the pairs closer than r + skin, built with a cell grid
(:func:`_candidates`), rebuilt when an agent has moved more than skin/2, so every pair closer
than r is always in the list and the hysteresis update is exact; between full passes the
hysteresis visits only a watch list (:func:`_hysteresis_full`).

Speed (docs/campaign.md "How the compiled loop is fast"): SIMD per-pair arithmetic with one
division per pair, vector gather/scatter, fixed-order sums so that the result does
not depend on the vector width or the worker.

``min_pair_distance`` is exact whenever it is below r + skin/2 (the list holds every such pair); a
fleet whose agents never come that close reports the smallest candidate distance, or the exact
initial/final value, whichever is smaller (documented in the README).
"""

from __future__ import annotations

import math
import time

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic




def supports(mission) -> bool:
    """True when :func:`simulate_summary` covers the mission (law flocking, common radius, no
    obstacles; a goal only on the velocity spread, the one series the loop keeps)."""
    m = mission.model
    g = m.goal
    goal_ok = g is None or (g.position_spread is None and g.leader_velocity_error is None)
    return m.law == "flocking" and not mission.directed_sensing and not m.obstacles and goal_ok


# ----------------------------------------------------------------------------------- kernels
# Layout. The fleet is one array Y (N, 2n) = [p | v] per agent, and a Runge-Kutta stage derivative
# K (N, 2n) = [v | a]. The interaction pairs are kept sorted by (a, b), a < b, with CSR offsets
# st (N + 1,) by first agent. One force evaluation is three loops: gather the pair differences into
# structure-of-arrays rows D (2n, ne) (scalar: indexed loads), the per-pair arithmetic over those
# rows (LLVM turns it into SIMD code: branch-free, one division per pair), and a scatter of the
# antisymmetric pair term back to the agents.
#
# Numba settings: error_model="numpy" drops the ZeroDivisionError branch numba puts behind every
# division (it blocks vectorisation); "contract" lets LLVM fuse a*b + c into FMA. No reassociation:
# every sum is taken in a fixed order, so a trial gives the same bits on every worker. The fleet's
# dimension n reaches the kernels as the length of the tuple ``dims`` (a compile-time constant:
# numba compiles one specialisation per n, and the per-component loops unroll).
_FM = dict(cache=True, error_model="numpy", fastmath={"contract"})
_INL = dict(inline="always", **_FM)


@intrinsic
def _f64_from_bits(typingctx, x):
    """The float64 whose IEEE-754 bit pattern is the int64 ``x`` (an LLVM bitcast, vectorisable;
    used to build 2**m exactly as ((m + 1023) << 52))."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


def _vec_ptr(context, builder, aryty, ary, inds, width):
    """Pointer to ``width`` consecutive float64 of a C-contiguous array, from element ``inds``."""
    ptr = cgutils.get_item_pointer(context, builder, aryty, ary, inds)
    return builder.bitcast(ptr, ir.VectorType(ir.DoubleType(), width).as_pointer())


def _pairs_codegen(context, builder, signature, args):
    """Shared opening of the pair intrinsics (args: array, ea, eb, k, array, dims): the four
    arrays' structs and, for j < 4, the agents (ea[k + j], eb[k + j])."""
    tys = signature.args
    arys = [context.make_array(tys[i])(context, builder, args[i]) for i in (0, 1, 2, 4)]
    i64 = ir.IntType(64)
    agents = []
    for j in range(4):
        kj = builder.add(args[3], ir.Constant(i64, j))
        agents.append((builder.load(cgutils.get_item_pointer(context, builder, tys[1], arys[1], [kj])),
                       builder.load(cgutils.get_item_pointer(context, builder, tys[2], arys[2], [kj]))))
    return arys[0], arys[3], agents


def _lanes(builder, vecs, lane):
    """The vector (vecs[0][lane], vecs[1][lane], ...): one column of the block whose rows are
    ``vecs`` (LLVM turns these element moves into shuffles)."""
    i32 = ir.IntType(32)
    out = ir.Constant(ir.VectorType(ir.DoubleType(), len(vecs)), ir.Undefined)
    for j, v in enumerate(vecs):
        out = builder.insert_element(out, builder.extract_element(v, ir.Constant(i32, lane)), ir.Constant(i32, j))
    return out


@intrinsic
def _gather4(typingctx, Y, ea, eb, k, D, dims):
    """Pairs k … k+3: D[:, k + j] = Y[ea[k + j]] − Y[eb[k + j]] (rows p then v), each agent row
    (2n float64, n = len(dims)) loaded as one vector, one vector subtraction per pair, then the
    4 × 2n block transposed into D's rows (numba's own loop gathers element by element).
    Y (N, 2n), D (2n, ≥k+4) C-contiguous; the same subtractions as the scalar loop, so the same
    bits."""
    if Y.layout != "C" or D.layout != "C" or not isinstance(dims, types.UniTuple):
        return None
    width = 2 * dims.count
    sig = types.void(Y, ea, eb, k, D, dims)

    def codegen(context, builder, signature, args):
        Yt, Dt = signature.args[0], signature.args[4]
        Ya, Da, agents = _pairs_codegen(context, builder, signature, args)
        i64 = ir.IntType(64)
        zero = ir.Constant(i64, 0)
        rows = []
        for a, b in agents:
            va = builder.load(_vec_ptr(context, builder, Yt, Ya, [a, zero], width), align=8)
            vb = builder.load(_vec_ptr(context, builder, Yt, Ya, [b, zero], width), align=8)
            rows.append(builder.fsub(va, vb))
        for c in range(width):  # column c of the 4 × 2n block is D's row c
            builder.store(_lanes(builder, rows, c),
                          _vec_ptr(context, builder, Dt, Da, [ir.Constant(i64, c), args[3]], 4), align=8)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _scatter4(typingctx, G, ea, eb, k, U, dims):
    """Pairs k … k+3 in order: U[ea[k + j]] −= g_j, U[eb[k + j]] += g_j with
    g_j = G[:n, k + j], each agent row of U (n float64) read and written as one vector. The loads
    and stores stay in program order (a pair's agents may repeat within the four), so the result
    is the scalar loop's, bit for bit. G (≥n, ≥k+4), U (N, n) C-contiguous."""
    if G.layout != "C" or U.layout != "C" or not isinstance(dims, types.UniTuple):
        return None
    n = dims.count
    sig = types.void(G, ea, eb, k, U, dims)

    def codegen(context, builder, signature, args):
        Gt, Ut = signature.args[0], signature.args[4]
        Ga, Ua, agents = _pairs_codegen(context, builder, signature, args)
        i64 = ir.IntType(64)
        zero = ir.Constant(i64, 0)
        grows = [builder.load(_vec_ptr(context, builder, Gt, Ga, [ir.Constant(i64, c), args[3]], 4), align=8)
                 for c in range(n)]
        for j, (a, b) in enumerate(agents):
            g = _lanes(builder, grows, j)  # pair j's g (n,): column j of G's four-pair block
            pa = _vec_ptr(context, builder, Ut, Ua, [a, zero], n)
            builder.store(builder.fsub(builder.load(pa, align=8), g), pa, align=8)
            pb = _vec_ptr(context, builder, Ut, Ua, [b, zero], n)
            builder.store(builder.fadd(builder.load(pb, align=8), g), pb, align=8)
        return context.get_dummy_value()

    return sig, codegen


@njit(**_INL)
def _tanh_nd(x):
    """tanh(x) as (numerator, denominator), branch-free so that a loop of it vectorises and
    several quotients can share one division.

    tanh x = (1 − e)/(1 + e), e = e^{−2x} = 2^m e^ρ (x clamped to ±22, where tanh is ±1 in
    double precision; m = round(−2x/ln 2), ρ the reduced argument, |ρ| ≤ ln2/2). Cephes's exp
    writes e^ρ = B/A with A = Q(ρ²) − ρP(ρ²), B = Q(ρ²) + ρP(ρ²), so, with s = 2^m,
    tanh x = ((1 − s)Q − (1 + s)ρP) / ((1 + s)Q − (1 − s)ρP). For |x| < 0.17 (m = 0) the
    numerator is exactly −2ρP, so small arguments keep full relative precision. Within 2.5 ulp
    of numpy's tanh everywhere (tests/test_sweep_compiled.py).
    """
    y = -2.0 * min(max(x, -22.0), 22.0)
    m = math.floor(y * 1.4426950408889634 + 0.5)
    rho = (y - m * 6.93145751953125e-1) - m * 1.42860682030941723212e-6
    rr = rho * rho
    pe = rho * ((1.26177193074810590878e-4 * rr + 3.02994407707441961300e-2) * rr + 9.99999999999999999910e-1)
    qe = ((3.00198505138664455042e-6 * rr + 2.52448340349684104192e-3) * rr + 2.27265548208155028766e-1) * rr + 2.0
    s = _f64_from_bits((np.int64(m) + 1023) << 52)
    return (1.0 - s) * qe - (1.0 + s) * pe, (1.0 + s) * qe - (1.0 - s) * pe


@njit(**_INL)
def _tanh(x):
    """tanh(x) within 2.5 ulp of numpy's (see :func:`_tanh_nd`)."""
    a, b = _tanh_nd(x)
    return a / b


@njit(**_INL)
def _apf_nd(s, r, d, psi_max):
    """The APF of (4.18) at distance s (saturated into [0, r]) as two numerators over one
    denominator: returns (nf, nψ, den) with φ(s)/max(s, 1e-12) = nf/den and ψ(s) = nψ/den,
    den = g²·max(s, 1e-12), g = r(r − s)s + (d − s)²."""
    t = min(max(s, 0.0), r)
    e = d - t
    g = r * (r - t) * t + e * e
    gs = g * max(s, 1e-12)
    return -psi_max * r * e * (2.0 * t * (r - t) + e * (r - 2.0 * t)), psi_max * e * e * gs, g * gs


@njit(**_INL)
def _psi(s, r, d, psi_max):
    """The APF ψ of (4.18), s saturated into [0, r]."""
    t = min(max(s, 0.0), r)
    f = (d - t) * (d - t)
    return psi_max * f / (r * (r - t) * t + f)


@njit(**_INL)
def _sum(x, m):
    """Σ x[:m] in a fixed order (eight interleaved partial sums, then a fixed tree)."""
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
    k = 0
    while k + 8 <= m:
        a0 += x[k]
        a1 += x[k + 1]
        a2 += x[k + 2]
        a3 += x[k + 3]
        a4 += x[k + 4]
        a5 += x[k + 5]
        a6 += x[k + 6]
        a7 += x[k + 7]
        k += 8
    while k < m:
        a0 += x[k]
        k += 1
    return ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))


@njit(**_FM)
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


@njit(**_FM)
def _candidates(Y, cs, dims):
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
                s2 = _dist2(Y, i, j, dims)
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


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def _connected(N, ea, eb, ne):
    parent = np.arange(N)
    comps = N
    for k in range(ne):
        x = _find(parent, ea[k])
        y = _find(parent, eb[k])
        if x != y:
            parent[x] = y
            comps -= 1
    return comps <= 1


@njit(**_INL)
def _tanh_nd_small(x):
    """tanh(x) for |x| < 0.625 as (numerator, denominator): Cephes's rational x + x s P(s)/Q(s),
    s = x² (a third of the work of :func:`_tanh_nd`)."""
    s = x * x
    P = (-9.64399179425052238628e-1 * s - 9.92877231001918586564e1) * s - 1.61468768441708447952e3
    Q = ((s + 1.12811678491632931402e2) * s + 2.23548839060100448583e3) * s + 4.84406305325125486048e3
    return x * Q + x * s * P, Q


@njit(**_FM)
def _pair_loop(D, ne, r, d, psi_max, vg, inv_vs, EW, G, small, dims):
    """The pairs k < ne of :func:`_pair_terms`; ``small``: every |v_ab,c|/σ_v < 0.625 (the short
    tanh applies). One vectorised loop per dimension, one division per pair."""
    n = len(dims)
    x0 = D[0]
    g0 = G[0]
    ge = G[n]
    if n == 1:
        v0 = D[1]
        for k in range(ne):
            nf, np_, dn = _apf_nd(abs(x0[k]), r, d, psi_max)
            n0, d0 = _tanh_nd_small(v0[k] * inv_vs) if small else _tanh_nd(v0[k] * inv_vs)
            R = 1.0 / (dn * d0)
            g0[k] = nf * d0 * R * x0[k] + vg * n0 * dn * R
            ge[k] = EW[k] * np_ * d0 * R
    elif n == 2:
        x1 = D[1]
        v0 = D[2]
        v1 = D[3]
        g1 = G[1]
        for k in range(ne):
            nf, np_, dn = _apf_nd(math.sqrt(x0[k] * x0[k] + x1[k] * x1[k]), r, d, psi_max)
            n0, d0 = _tanh_nd_small(v0[k] * inv_vs) if small else _tanh_nd(v0[k] * inv_vs)
            n1, d1 = _tanh_nd_small(v1[k] * inv_vs) if small else _tanh_nd(v1[k] * inv_vs)
            R = 1.0 / (dn * (d0 * d1))
            dd = (d0 * d1) * R
            q = vg * dn * R
            f = nf * dd
            g0[k] = f * x0[k] + q * (d1 * n0)
            g1[k] = f * x1[k] + q * (d0 * n1)
            ge[k] = EW[k] * np_ * dd
    else:
        x1 = D[1]
        x2 = D[2]
        v0 = D[3]
        v1 = D[4]
        v2 = D[5]
        g1 = G[1]
        g2 = G[2]
        for k in range(ne):
            nf, np_, dn = _apf_nd(math.sqrt(x0[k] * x0[k] + x1[k] * x1[k] + x2[k] * x2[k]), r, d, psi_max)
            n0, d0 = _tanh_nd_small(v0[k] * inv_vs) if small else _tanh_nd(v0[k] * inv_vs)
            n1, d1 = _tanh_nd_small(v1[k] * inv_vs) if small else _tanh_nd(v1[k] * inv_vs)
            n2, d2 = _tanh_nd_small(v2[k] * inv_vs) if small else _tanh_nd(v2[k] * inv_vs)
            R = 1.0 / (dn * (d0 * d1 * d2))
            dd = (d0 * d1 * d2) * R
            q = vg * dn * R
            f = nf * dd
            g0[k] = f * x0[k] + q * (d1 * d2 * n0)
            g1[k] = f * x1[k] + q * (d0 * d2 * n1)
            g2[k] = f * x2[k] + q * (d0 * d1 * n2)
            ge[k] = EW[k] * np_ * dd


@njit(**_FM)
def _pair_terms(D, ne, r, d, psi_max, vg, inv_vs, EW, G, dims):
    """Per pair k < ne, from D (2n, ne) = [p_a − p_b | v_a − v_b]: G[c, k] = φ(s)/s·(p_a − p_b)_c
    + c_v tanh((v_a − v_b)_c/σ_v) (the pair term of (4.4)) and G[n, k] = EW[k]·ψ(s) (its energy
    share in (4.9)). When every tanh argument is below 0.625 (a flock near alignment) the short
    tanh serves all pairs."""
    n = len(dims)
    big = 0
    for c in range(n):
        vc = D[n + c]
        for k in range(ne):
            big += abs(vc[k] * inv_vs) >= 0.625
    if big == 0:
        _pair_loop(D, ne, r, d, psi_max, vg, inv_vs, EW, G, True, dims)
    else:
        _pair_loop(D, ne, r, d, psi_max, vg, inv_vs, EW, G, False, dims)


@njit(**_FM)
def _accel(Y, K, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
           hidx, hval, lp, lv, xg, inv_xs, ng, D, G, U, L, first, Y0, alpha, Yn, dims):
    """One evaluation of the closed loop at the stage state Y (N, 2n): K[:, :n] = v and
    K[:, n:] = the clamped acceleration u·scale/m, u of (4.4)/(4.22) over the ne on-pairs
    (ea, eb) and the informed agents hidx (gains hval); the clamp engages where
    ‖u_i‖ > ū_i(1 + 1e-9), i.e. ‖u_i‖² > thr2_i.

    Returns (clamp engaged, max_i ‖u_i‖/ū_i, Σ_pairs EW ψ); the last two only when ``first``
    (the step's first stage; else 0). D (2n, ≥ne), G (n+1, ≥ne), U (N, n) are scratch; L (N, n)
    holds the leader terms (rows hidx written here, the others stay 0). With alpha ≠ 0 it also
    writes the next Runge-Kutta stage state Yn = Y0 + alpha·K (Yn must not be Y)."""
    n = len(dims)
    N = Y.shape[0]
    k0 = 0
    while k0 + 4 <= ne:  # four pairs at a time, agent rows as vectors
        _gather4(Y, ea, eb, k0, D, dims)
        k0 += 4
    for k in range(k0, ne):  # gather the pair differences
        a = ea[k]
        b = eb[k]
        for c in range(2 * n):
            D[c, k] = Y[a, c] - Y[b, c]
    _pair_terms(D, ne, r, d, psi_max, vg, inv_vs, EW, G, dims)
    u = U.reshape(-1)
    for i in range(u.shape[0]):
        u[i] = 0.0
    k0 = 0
    while k0 + 4 <= ne:
        _scatter4(G, ea, eb, k0, U, dims)
        k0 += 4
    for k in range(k0, ne):  # scatter: u_a −= κ_a g_ab, u_b += κ_b g_ab (κ applied per agent below)
        a = ea[k]
        b = eb[k]
        for c in range(n):
            g = G[c, k]
            U[a, c] -= g
            U[b, c] += g
    for q in range(hidx.shape[0]):  # leader terms of (4.22), informed agents only
        i = hidx[q]
        for c in range(n):
            L[i, c] = -hval[q] * (xg * _tanh((Y[i, c] - lp[c]) * inv_xs) + ng * _tanh((Y[i, n + c] - lv[c]) * inv_vs))
    nclamp = 0
    smax = 0.0
    for i in range(N):  # u_i = κ_i Σ ± g + leader term; clamp; K_i = [v_i | u_i·scale/m_i]
        ki = kappa[i]
        s = 0.0
        for c in range(n):
            x = U[i, c] * ki + L[i, c]
            U[i, c] = x
            s += x * x
        scale = invm[i]
        if has_ub:
            if first:
                smax = max(smax, s * inv_ub2[i])
            if s > thr2[i]:  # rare: the clamp engages
                nclamp += 1
                scale = ub[i] / math.sqrt(s) * invm[i]
        for c in range(n):
            kv = Y[i, n + c]
            ka = U[i, c] * scale
            K[i, c] = kv
            K[i, n + c] = ka
            if alpha != 0.0:
                Yn[i, c] = Y0[i, c] + alpha * kv
                Yn[i, n + c] = Y0[i, n + c] + alpha * ka
    return nclamp > 0, math.sqrt(smax), _sum(G[n], ne) if first else 0.0


@njit(**_INL)
def _dist2(Y, a, b, dims):
    """‖p_a − p_b‖² from the positions Y[:, :n]."""
    s2 = 0.0
    for c in range(len(dims)):
        dx = Y[a, c] - Y[b, c]
        s2 += dx * dx
    return s2


@njit(**_INL)
def _switch(on, k, s2, r2, re2):
    """Definition 3.2 for candidate k at squared distance s2: an on-pair switches off at
    distance ≥ r, an off-pair on below r − ε (r2 = r², re2 = (r − ε)²); ``on`` holds 1/0.
    Returns (removed, added) as 0/1, branch-free."""
    was = on[k]
    now = np.int8(s2 < (r2 if was else re2))
    on[k] = now
    return np.int64(was > now), np.int64(now > was)


@njit(**_FM)
def _hysteresis_full(Y, ca, cb, on, C, r, eps, chg, S2, watch, margin, min_pair, dims):
    """Definition 3.2 (:func:`_switch`) over all C candidates at positions Y[:, :n] (the indices
    of the pairs that switched go to chg[:removed + added], their squared distances to S2), then
    the watch list: the candidates within
    ``margin`` of a threshold (r for an on-pair, r − ε for an off-pair) or of the smallest
    distance so far. Until every agent has moved less than margin/2 since this check, no other
    candidate can switch or set a new minimum (a distance changes by at most the sum of the two
    displacements), so :func:`_hysteresis_watched` only visits the watch list. Returns (removed,
    added, smallest squared distance, watch-list length)."""
    r2 = r * r
    re2 = (r - eps) * (r - eps) if r > eps else -1.0
    rem = 0
    add = 0
    mn = np.inf
    for k in range(C):
        s2 = _dist2(Y, ca[k], cb[k], dims)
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


@njit(**_FM)
def _hysteresis_watched(Y, ca, cb, on, watch, nw, r, eps, chg, dims):
    """Definition 3.2 over the watched candidates watch[:nw] only (see
    :func:`_hysteresis_full`)."""
    r2 = r * r
    re2 = (r - eps) * (r - eps) if r > eps else -1.0
    rem = 0
    add = 0
    mn = np.inf
    for w in range(nw):
        k = watch[w]
        s2 = _dist2(Y, ca[k], cb[k], dims)
        mn = min(mn, s2)
        chg[rem + add] = k
        dr, da = _switch(on, k, s2, r2, re2)
        rem += dr
        add += da
    return rem, add, mn


@njit(**_FM)
def _max_disp2(Y, P1, P2, dims):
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


@njit(**_FM)
def _switched_energy(Y, ca, cb, on, W, chg, nchg, r, d, psi_max, dims):
    """Σ over the switched pairs chg[:nchg] of ±W·ψ(s): + for a pair now off, − for one now on
    (the energy over the old edge set minus that over the new one, at the same positions)."""
    E = 0.0
    for q in range(nchg):
        k = chg[q]
        e = W[k] * _psi(math.sqrt(_dist2(Y, ca[k], cb[k], dims)), r, d, psi_max)
        E += -e if on[k] else e
    return E


@njit(**_FM)
def _compact(ca, cb, on, C, W, ea, eb, EW, cpos):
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


@njit(**_FM)
def _edit_pairs(ca, cb, on, W, chg, nchg, C, ea, eb, EW, ne, oa, ob, oW, cpos):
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


@njit(**_FM)
def _agent_terms(Y, omega, mass, hidx, hval, has_leader, lp, lv, xg, xs, T, dims):
    """(E_agents, spread): the agent part of the energy, (4.9) (leaderless: kinetic energy about
    the ω_i m_i-weighted mean velocity) or (4.25) (about the leader's velocity, plus the leader
    potential), and 2·max_i ‖v_i − mean v‖ (the alignment proxy of the convergence time).
    T (N) scratch."""
    n = len(dims)
    N = Y.shape[0]
    E = 0.0
    vbar = np.zeros(n)
    mean = np.zeros(n)
    for c in range(n):
        for i in range(N):
            T[i] = Y[i, n + c]
        mean[c] = _sum(T, N) / N
    if not has_leader:
        for i in range(N):
            T[i] = omega[i] * mass[i]
        W = _sum(T, N)
        for c in range(n):
            for i in range(N):
                T[i] = omega[i] * mass[i] * Y[i, n + c]
            vbar[c] = _sum(T, N) / W
    else:
        for c in range(n):
            vbar[c] = lv[c]
        for q in range(hidx.shape[0]):
            i = hidx[q]
            lc = 0.0
            for c in range(n):
                x = abs((Y[i, c] - lp[c]) / xs)
                lc += x + math.log1p(math.exp(-2.0 * x)) - math.log(2.0)
            E += omega[i] * hval[q] * xg * xs * lc
    m = 0.0
    for i in range(N):
        k2 = 0.0
        s = 0.0
        for c in range(n):
            dv = Y[i, n + c] - vbar[c]
            k2 += dv * dv
            dm = Y[i, n + c] - mean[c]
            s += dm * dm
        T[i] = 0.5 * omega[i] * mass[i] * k2
        m = max(m, s)
    return E + _sum(T, N), 2.0 * math.sqrt(m)


@njit(**_FM)
def _rk4_update(Y, k1, k2, k3, k4, w):
    """Y += w (k1 + 2 k2 + 2 k3 + k4), w = h/6."""
    y = Y.reshape(-1)
    a = k1.reshape(-1)
    b = k2.reshape(-1)
    e = k3.reshape(-1)
    f = k4.reshape(-1)
    for i in range(y.shape[0]):
        y[i] = y[i] + w * (a[i] + 2 * b[i] + 2 * e[i] + f[i])


@njit(**_FM)
def _carry(ca, cb, on, na, nb, N):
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


@njit(**_FM)
def _alloc(C, n):
    """Storage for up to C candidate pairs: the on-pair lists ea, eb, EW and their spares (a
    switch copies into those), the pair scratch D (2n, C) and G (n + 1, C), and the hysteresis's
    chg, S2 and watch."""
    return (np.empty(C, dtype=np.int64), np.empty(C, dtype=np.int64), np.empty(C),
            np.empty(C, dtype=np.int64), np.empty(C, dtype=np.int64), np.empty(C),
            np.empty((2 * n, C)), np.empty((n + 1, C)),
            np.empty(C, dtype=np.int64), np.empty(C), np.empty(C, dtype=np.int64))


@njit(**_INL)
def _step_length(k, steps, dt, T_end):
    """Length of step k: dt, the last one cut at T_end."""
    return min(dt, T_end - k * dt) if k == steps - 1 else dt


@njit(**_FM)
def _run(p, v, mass, kappa, omega, ub, has_ub, r, eps, d, psi_max, vg, vs, h, has_leader, LP, LV,
         xg, xs, ng, dt, T_end, steps, skin, spread_out, dims):
    """The whole closed loop; p, v (N, n) in, returns (min_pair, lost, added, switches,
    connected_all, max_ratio, clamp_steps, E0, E_end, inc_max, Y) with Y (N, 2n) = [p | v] at
    T_end."""
    n = len(dims)
    N = p.shape[0]
    Y = np.empty((N, 2 * n))
    for i in range(N):
        for c in range(n):
            Y[i, c] = p[i, c]
            Y[i, n + c] = v[i, c]
    inv_vs = 1.0 / vs
    inv_xs = 1.0 / xs
    invm = 1.0 / mass
    if has_leader:
        hidx = np.nonzero(h)[0]
    else:
        hidx = np.zeros(0, dtype=np.int64)
    hval = h[hidx].copy()
    wk = omega * kappa
    T = np.empty(N)
    U = np.empty((N, n))
    L = np.zeros((N, n))
    inv_ub2 = 1.0 / (ub * ub)
    thr2 = (ub * (1.0 + 1e-9)) ** 2

    ca, cb = _candidates(Y, r + skin, dims)
    C = ca.shape[0]
    W = 0.5 * (wk[ca] + wk[cb])
    ea, eb, EW, ea2, eb2, EW2, D, G, chg, S2, watch = _alloc(C, n)
    on = np.zeros(C, dtype=np.int8)
    margin = 0.5 * skin
    # from all-off with ε = 0: on ⇔ s < r
    _, _, mn, nw = _hysteresis_full(Y, ca, cb, on, C, r, 0.0, chg, S2, watch, margin, np.inf, dims)
    min_pair = math.sqrt(mn)
    Pref = Y.copy()  # positions at the last neighbour-list build
    Pw = Y.copy()  # positions at the last full hysteresis check
    full = True
    cpos = np.zeros(C + 1, dtype=np.int64)
    ne = _compact(ca, cb, on, C, W, ea, eb, EW, cpos)
    connected_all = _connected(N, ea, eb, ne)
    k1 = np.empty((N, 2 * n))
    k2 = np.empty((N, 2 * n))
    k3 = np.empty((N, 2 * n))
    k4 = np.empty((N, 2 * n))
    Ysa = np.empty((N, 2 * n))  # Runge-Kutta stage states
    Ysb = np.empty((N, 2 * n))
    c1, max_ratio, Ep = _accel(Y, k1, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                               hidx, hval, LP[0], LV[0], xg, inv_xs, ng, D, G, U, L, True, Y,
                               0.5 * _step_length(0, steps, dt, T_end), Ysa, dims)
    E_rest, spread0 = _agent_terms(Y, omega, mass, hidx, hval, has_leader, LP[0], LV[0], xg, xs, T, dims)
    E = Ep + E_rest
    E0 = E
    interval_min = E
    inc_max = 0.0
    lost = 0
    added = 0
    switches = 0
    clamp_steps = 0
    spread_out[0] = spread0
    half2 = (0.5 * skin) ** 2
    for k in range(steps):
        hh = _step_length(k, steps, dt, T_end)
        c2, _, _ = _accel(Ysa, k2, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                          hidx, hval, LP[2 * k + 1], LV[2 * k + 1], xg, inv_xs, ng, D, G, U, L, False, Y, 0.5 * hh, Ysb, dims)
        c3, _, _ = _accel(Ysb, k3, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                          hidx, hval, LP[2 * k + 1], LV[2 * k + 1], xg, inv_xs, ng, D, G, U, L, False, Y, hh, Ysa, dims)
        c4, _, _ = _accel(Ysa, k4, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                          hidx, hval, LP[2 * k + 2], LV[2 * k + 2], xg, inv_xs, ng, D, G, U, L, False, Y, 0.0, Ysb, dims)
        _rk4_update(Y, k1, k2, k3, k4, hh / 6.0)
        if c1 or c2 or c3 or c4:
            clamp_steps += 1
        L1p = LP[2 * k + 2]
        L1v = LV[2 * k + 2]
        E_rest, sp = _agent_terms(Y, omega, mass, hidx, hval, has_leader, L1p, L1v, xg, xs, T, dims)
        spread_out[k + 1] = sp
        # neighbour list: rebuild when an agent moved more than skin/2 since Pref
        dref, dw = _max_disp2(Y, Pref, Pw, dims)
        rebuilt = dref > half2
        full = full or rebuilt or dw >= (0.5 * margin) ** 2
        if rebuilt:
            na, nb_ = _candidates(Y, r + skin, dims)
            on = _carry(ca, cb, on, na, nb_, N)
            ca, cb = na, nb_
            C = ca.shape[0]
            W = 0.5 * (wk[ca] + wk[cb])
            if C > ea.shape[0]:
                ea, eb, EW, ea2, eb2, EW2, D, G, chg, S2, watch = _alloc(C, n)
            Pref[:, :] = Y
        # hysteresis (Definition 3.2) and the step's minimum pair distance
        if full:
            rem, add, mn, nw = _hysteresis_full(Y, ca, cb, on, C, r, eps, chg, S2, watch, margin, min_pair, dims)
            Pw[:, :] = Y
            full = False
        else:
            rem, add, mn = _hysteresis_watched(Y, ca, cb, on, watch, nw, r, eps, chg, dims)
        min_pair = min(min_pair, math.sqrt(mn))
        switched = rem > 0 or add > 0
        if rebuilt:
            cpos = np.zeros(C + 1, dtype=np.int64)
            ne = _compact(ca, cb, on, C, W, ea, eb, EW, cpos)
        elif switched:
            ne = _edit_pairs(ca, cb, on, W, chg, rem + add, C, ea, eb, EW, ne, ea2, eb2, EW2, cpos)
            ea, ea2 = ea2, ea
            eb, eb2 = eb2, eb
            EW, EW2 = EW2, EW
        h_next = 0.0 if k == steps - 1 else 0.5 * _step_length(k + 1, steps, dt, T_end)
        c1, mr, Ep = _accel(Y, k1, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                            hidx, hval, L1p, L1v, xg, inv_xs, ng, D, G, U, L, True, Y, h_next, Ysa, dims)
        max_ratio = max(max_ratio, mr)
        E_new = Ep + E_rest
        E_end = E_new  # the energy at the new state over the old edge set (before the switch)
        if switched:
            E_end += _switched_energy(Y, ca, cb, on, W, chg, rem + add, r, d, psi_max, dims)
        inc_max = max(inc_max, E_end - interval_min)
        interval_min = min(interval_min, E_end)
        if switched:
            lost += rem
            added += add
            switches += 1
            if rem and connected_all:
                connected_all = _connected(N, ea, eb, ne)
            interval_min = E_new
        E = E_new
    return min_pair, lost, added, switches, connected_all, max_ratio, clamp_steps, E0, E, inc_max, Y


# ----------------------------------------------------------------------------------- driver
def simulate_summary(mission, *, seed: int | None = None, duration: float | None = None,
                     controller=None, state=None, check=None, skin: float | None = None) -> dict:
    """Run ``mission`` through the compiled loop and return ``simulate``'s summary keys (those a
    campaign row uses) plus ``velocity_spread`` (steps + 1,) for the convergence time.

    Raises ValueError for a mission :func:`supports` rejects.
    """
    if not supports(mission):
        raise ValueError(f"mission {mission.model.name}: not covered by the compiled path")
    wall0 = time.perf_counter()
    from fleetctl import metrics
    from fleetctl.laws import build_controller
    from fleetctl.state import FleetState

    ctrl = controller or build_controller(mission)
    seed = int(mission.model.seed if seed is None else seed)
    T_end = float(mission.model.duration if duration is None else duration)
    dt = float(mission.model.dt)
    n_draws = 1
    if state is None:
        from fleetctl.mission.sampling import initial_state

        state, n_draws = initial_state(mission, np.random.default_rng(seed), check=check)
    p0 = np.array(state.p, dtype=np.float64, order="C")
    v0 = np.array(state.v, dtype=np.float64, order="C")
    N, n = p0.shape
    steps = max(1, int(math.ceil(T_end / dt - 1e-9)))
    fp = ctrl.fparams
    apf = fp.apf
    r = float(apf.r)
    eps = float(ctrl.epsilon)
    has_leader = ctrl.leader(0.0) is not None and fp.h is not None
    LP = np.zeros((2 * steps + 1, n))
    LV = np.zeros((2 * steps + 1, n))
    if has_leader:
        for k in range(steps):
            t = k * dt
            hh = _step_length(k, steps, dt, T_end)
            for j, tt in ((2 * k, t), (2 * k + 1, t + 0.5 * hh)):
                L = ctrl.leader(tt)
                LP[j], LV[j] = L.p, L.v
        L = ctrl.leader(T_end)
        LP[-1], LV[-1] = L.p, L.v
    ub = ctrl.input_bounds
    has_ub = ub is not None
    ubv = np.asarray(ub if has_ub else np.ones(N), float).reshape(N).copy()
    h = np.zeros(N) if fp.h is None else np.asarray(fp.h, float).copy()
    spread = np.empty(steps + 1)
    out = _run(p0.copy(), v0.copy(), np.asarray(fp.mass, float).copy(), np.asarray(fp.kappa, float).copy(),
               np.asarray(fp.omega, float).copy(), ubv, has_ub, r, eps, float(apf.d), float(apf.psi_max),
               float(fp.vel_gain), float(fp.vel_scale), h, has_leader, LP, LV, float(fp.xi_gain),
               float(fp.xi_scale), float(fp.nu_gain), dt, T_end, steps,
               0.1 * r if skin is None else float(skin), spread, (0,) * n)
    (min_pair, lost, added, switches, conn, max_ratio, clamp_steps, E0, E, inc_max, Y) = out
    p = np.ascontiguousarray(Y[:, :n])
    v = np.ascontiguousarray(Y[:, n:])
    min_pair = min(float(min_pair), metrics.min_pair_distance(p0), metrics.min_pair_distance(p))
    track = vel_err = None
    if has_leader:
        L = ctrl.leader(T_end)
        offs = np.zeros((N, n)) if mission.model.offsets is None else np.asarray(mission.model.offsets, float)
        informed = np.asarray(mission.model.leader.informed, int) - 1
        track = float(np.linalg.norm(p - offs - L.p, axis=1)[informed].max())
        vel_err = float(np.linalg.norm(v - L.v, axis=1).max())
    theorem = None
    if check is None:
        from fleetctl.theory import check_mission as check
    theorem = check(mission, FleetState(t=0.0, p=p0, v=v0)).to_dict()
    return {
        "mission": mission.model.name, "law": mission.model.law, "n_agents": int(N), "dim": int(n),
        "duration_s": T_end, "dt": dt, "steps": int(steps), "seed": seed, "n_draws": int(n_draws),
        "min_pair_distance": float(min_pair) if math.isfinite(min_pair) else None,
        "min_obstacle_clearance": None,
        "edges_lost": int(lost), "edges_added": int(added), "n_switches": int(switches),
        "connected_throughout": bool(conn), "strongly_connected_throughout": None,
        "max_input_ratio": float(max_ratio) if has_ub else None,
        "clamp_engaged_steps": int(clamp_steps),
        "final_velocity_spread": metrics.velocity_spread(v), "final_position_spread": metrics.position_spread(p),
        "energy_initial": float(E0), "energy_final": float(E), "energy_increase_max": float(inc_max),
        "leader_tracking_error_final": track, "leader_velocity_error_final": vel_err,
        "theorem_conditions": theorem, "wall_s": time.perf_counter() - wall0,
        "velocity_spread": spread, "final_p": p, "final_v": v,
    }
