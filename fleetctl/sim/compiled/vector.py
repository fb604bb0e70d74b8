"""Vector machinery of the compiled simulator: LLVM intrinsics for the pair gather and scatter,
an exact bit cast, and the fixed-order sum.

numba's own loops gather and scatter the pair differences element by element; the intrinsics
here load and store each agent row [p | v] as one LLVM vector, four pairs at a time, and
transpose the 4 × 2n block into the structure-of-arrays rows the per-pair loop of
:mod:`fleetctl.sim.compiled.forces` vectorises over (+25 % in 2-D, +15 % in 3-D). Each performs
exactly the scalar loop's subtractions and additions, in the scalar loop's order, so it gives
the same bits (tests/test_sweep_compiled.py compares them).

Shapes: Y (N, 2n) float64 [m | m/s], one row [p_i | v_i] per agent; ea, eb (ne,) int64 the
pairs' agents (ea < eb); D (2n, ≥ne) the pair differences [p_a − p_b | v_a − v_b] by row;
G (≥n, ≥ne) the pair terms g_ab by row; U (N, n) the agents' sums. Every array C-contiguous.
The fleet's dimension n arrives as the length of the tuple ``dims`` (a compile-time constant,
so each n gets its own specialisation and the per-component loops unroll).
"""

from __future__ import annotations

from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from fleetctl.sim.compiled.jit import INL


@intrinsic
def f64_from_bits(typingctx, x):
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
def gather4(typingctx, Y, ea, eb, k, D, dims):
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
def scatter4(typingctx, G, ea, eb, k, U, dims):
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


@njit(**INL)
def ordered_sum(x, m):
    """Σ x[:m] in a fixed order (eight interleaved partial sums, then a fixed tree), so that the
    result does not depend on the vector width. x (≥m,) float64."""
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
