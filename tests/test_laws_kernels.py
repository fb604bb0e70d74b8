"""The compiled flocking kernels (fleetctl.laws._kernels) against the one reference, bit for bit:
φ of the APF (4.18) (FlockingAPF.phi), the per-edge term of (4.4) and, on edge lists where every
agent has one neighbour (so no sum has a second term), the whole pair sum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleetctl.laws import _kernels as K
from fleetctl.laws import flocking as F
from fleetctl.laws.potentials import FlockingAPF


def _apfs(rng, k):
    for _ in range(k):
        r = float(rng.uniform(0.5, 5.0))
        yield FlockingAPF(r=r, d=float(rng.uniform(0.05, 0.95)) * r, psi_max=float(rng.uniform(0.1, 10.0)))


def test_kernel_phi_is_the_reference_phi_bit_for_bit():
    rng = np.random.default_rng(0)
    for apf in _apfs(rng, 50):
        r, d = apf.r, apf.d
        s = np.concatenate([np.linspace(0.0, r, 997), rng.uniform(-r, 2 * r, 500),
                            [0.0, d, r, -1e-300, 1e-300, 1e-13, np.nextafter(r, 0), np.nextafter(r, 2 * r), 10 * r]])
        got = np.array([K._flocking_phi(float(x), r, d, apf.psi_max) for x in s])
        assert np.array_equal(got, apf.phi(s))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_kernel_pair_coefficient_is_the_reference_bit_for_bit(n):
    """φ(s)/max(s, 1e-12) for one pair, at the distance the kernel measures (x² + y² + z² in order)."""
    rng = np.random.default_rng(n)
    for apf in _apfs(rng, 20):
        p = rng.uniform(-apf.r, apf.r, (200, n))
        p[:3] = p[3]  # coincident agents: s = 0
        for i in range(0, p.shape[0] - 1):
            s = math.sqrt(sum((p[i, c] - p[i + 1, c]) * (p[i, c] - p[i + 1, c]) for c in range(n)))
            ref = apf.phi(np.array([s])) / np.maximum(s, 1e-12)
            assert K._apf_coeff(p, i, i + 1, apf.r, apf.d, apf.psi_max) == ref[0]


@pytest.mark.parametrize("n", [1, 2, 3])
def test_kernel_velocity_term_is_the_reference_bit_for_bit(n):
    rng = np.random.default_rng(10 + n)
    N, E = 30, 80
    v = rng.normal(size=(N, n)) * rng.choice([0.01, 1.0, 30.0])
    src, dst = rng.integers(0, N, E).astype(np.int64), rng.integers(0, N, E).astype(np.int64)
    for scale in (1.0, 0.5, 0.7, 3.0, 1e-3):
        th = np.empty((E, n))
        K.velocity_diff_kernel(v, src, dst, E, scale, th)
        np.tanh(th, out=th)
        assert np.array_equal(th, np.tanh((v[dst] - v[src]) / scale))


def _matching(rng, N):
    perm = rng.permutation(N)
    a, b = perm[: N // 2], perm[N // 2:]
    return np.concatenate([a, b]).astype(np.int64), np.concatenate([b, a]).astype(np.int64)


@pytest.mark.parametrize("n", [1, 2])
def test_kernel_pair_sum_is_the_reference_bit_for_bit_on_matchings(n):
    """One neighbour per agent: the fast pair sum (both kernels: per edge, and per pair with the
    antisymmetric layout) returns exactly the reference's numbers (see the kernels' docstring for
    3-D distances and longer sums)."""
    rng = np.random.default_rng(20 + n)
    for apf in _apfs(rng, 40):
        N = 2 * int(rng.integers(1, 40))
        src, dst = _matching(rng, N)
        p = rng.uniform(0, 1.5 * apf.r, (N, n))
        p[dst[0]] = p[src[0]]  # one collision (s = 0)
        v = rng.normal(size=(N, n))
        gain, scale = float(rng.uniform(0.1, 3.0)), float(rng.choice([1.0, 0.3, 2.0]))
        for n_pairs in (None, N // 2):
            fast = K.flocking_pair_sum_fast(p, v, src, dst, n_pairs, apf, gain, scale)
            ref = F.flocking_pair_sum(p, v, src, dst, apf, gain, scale, n_pairs)
            assert np.array_equal(fast, ref), (N, n_pairs)
