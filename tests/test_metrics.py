"""Shared fleet metrics against brute force, including the convex-hull path for large fleets and
degenerate (collinear / coplanar) point sets."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl import metrics


def _brute_diameter(x):
    d = x[:, None, :] - x[None, :, :]
    return float(np.sqrt((d**2).sum(-1)).max())


@pytest.mark.parametrize("n", [1, 2, 7, 256, 257, 900])
@pytest.mark.parametrize("kind", ["gauss1", "gauss2", "gauss3", "circle3d", "line2d"])
def test_velocity_spread_is_the_exact_diameter(n, kind):
    rng = np.random.default_rng(n)
    t = np.linspace(0, 6, n)
    x = {"gauss1": rng.standard_normal((n, 1)), "gauss2": rng.standard_normal((n, 2)),
         "gauss3": rng.standard_normal((n, 3)),
         "circle3d": np.c_[np.cos(t), np.sin(t), np.zeros(n)],
         "line2d": np.outer(t, [1.0, -2.0])}[kind]
    expect = 0.0 if n < 2 else _brute_diameter(x)
    assert metrics.velocity_spread(x) == pytest.approx(expect, rel=1e-12, abs=1e-15)


def test_min_pair_distance_and_input_ratio():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 10, (300, 2))
    d = np.sqrt(((p[:, None] - p[None]) ** 2).sum(-1)) + np.eye(300) * 1e9
    assert metrics.min_pair_distance(p) == pytest.approx(d.min())
    assert metrics.min_pair_distance(p[:1]) == float("inf")
    u = rng.standard_normal((300, 2))
    b = rng.uniform(1, 3, 300)
    assert metrics.input_ratio(u, b) == pytest.approx((np.linalg.norm(u, axis=1) / b).max())
    assert metrics.input_ratio(u, None) is None
