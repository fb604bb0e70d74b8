"""Artificial potential functions (APFs) of the thesis, vectorised over distances.

Every APF object gives, for an array of distances ``s`` (E,) [m]:

* ``psi(s)``: the potential ψ(s) (E,) [energy units; the laws treat it as J for unit mass],
* ``phi(s)``: its derivative φ(s) = ∂ψ/∂s (E,) [N],
* ``phi_over_s(s)``: φ(s)/s (E,) [N/m], evaluated without the 0/0 at s = 0 where the APF
  allows it, so that the gradient ∇_{p_i} ψ(‖p_ij‖) = φ(‖p_ij‖)/‖p_ij‖ · p_ij (E, n),
* ``phi_hat``: φ̂ = max_{s∈[0, r]} |φ(s)| (the bound used in (4.5), (4.15), (4.26), (4.32), (4.35)).

APFs are defined on [0, r]. Edges with ‖p_ij‖ ≥ r are removed by the hysteresis process
(Definition 3.2), but a law may be evaluated in between (e.g. at Runge-Kutta stages), so the
distance is saturated at r: ψ(s) = ψ(r), φ(s) = φ(r) for s > r. This keeps the APFs bounded by
ψ̂ and |φ| ≤ φ̂ in *every* state, which the input conditions rely on.

Classes:
    BoundedAPF   (3.31)  ψ(s) = ψ̂ s² / (ψ̂ (r − s) + s²),   consensus on proximity graphs.
    FlockingAPF  (4.18)  ψ(s) = ψ̂ (d − s)² / (r (r − s) s + (d − s)²),   flocking, minimum at d.
    ObstacleAPF  (4.33)  ψ(s) = ψ̂_o (r_o − s)² / r_o² on [0, r_o], 0 beyond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_TINY = 1e-12


def _max_abs(fun, lo: float, hi: float) -> float:
    """max_{s∈[lo, hi]} |fun(s)| by a dense grid refined around the best sample (then a small
    relative safety margin so that bounds built on it hold with round-off)."""
    s = np.linspace(lo, hi, 20001)
    y = np.abs(fun(s))
    k = int(np.argmax(y))
    a, b = s[max(k - 1, 0)], s[min(k + 1, s.size - 1)]
    s2 = np.linspace(a, b, 2001)
    best = max(float(y.max()), float(np.abs(fun(s2)).max()))
    return best * (1.0 + 1e-9)


@dataclass(frozen=True)
class BoundedAPF:
    """Bounded APF (3.31) for consensus over proximity graphs (Section 3.2.1).

    ψ(s) = ψ̂ s² / (ψ̂ (r − s) + s²) on [0, r]: ψ(0) = 0, increasing, ψ(r) = ψ̂ (property (i)),
    φ(s) = ψ̂² s (2r − s) / (ψ̂ (r − s) + s²)² > 0 on (0, r) (property (ii)),
    φ(s)/s → 2/r as s → 0 (property (iii)).

    Attributes:
        r: sensing radius [m].
        psi_max: ψ̂ > 0.
    """

    r: float
    psi_max: float

    def _g(self, s):
        return self.psi_max * (self.r - s) + s * s

    def psi(self, s):
        s = np.minimum(np.asarray(s, dtype=float), self.r)
        return self.psi_max * s * s / self._g(s)

    def phi_over_s(self, s):
        s = np.minimum(np.asarray(s, dtype=float), self.r)
        g = self._g(s)
        return self.psi_max**2 * (2.0 * self.r - s) / (g * g)

    def phi(self, s):
        s = np.minimum(np.asarray(s, dtype=float), self.r)
        return s * self.phi_over_s(s)

    def dphi(self, s):
        """ψ''(s) = ψ̂² [2(r − s) g − 2s(2r − s) g'] / g³ with g = ψ̂(r − s) + s², g' = 2s − ψ̂
        (E,) [N/m]: the stiffness of one edge along its own direction (s saturated at r like
        φ). It grows like 2ψ̂³/r⁴ towards s = r, which is what makes a large ψ̂ stiff."""
        s = np.minimum(np.asarray(s, dtype=float), self.r)
        g = self._g(s)
        return self.psi_max**2 * (2.0 * (self.r - s) * g - 2.0 * s * (2.0 * self.r - s) * (2.0 * s - self.psi_max)) / g**3

    @property
    def phi_hat(self) -> float:
        return _max_abs(self.phi, 0.0, self.r)


@dataclass(frozen=True)
class FlockingAPF:
    """Flocking APF (4.18) of Example 4.1, unscaled (κ_ij multiplies it, (4.10)).

    ψ(s) = ψ̂ (d − s)² / (r (r − s) s + (d − s)²) on [0, r]:
    ψ(0) = ψ(r) = ψ̂, ψ(d) = 0 (the unique minimum, properties (i)-(ii) of Section 4.1.1),
    φ(s) = −ψ̂ r (d − s) [2 s (r − s) + (d − s)(r − 2s)] / (r (r − s) s + (d − s)²)²,
    φ(0) = −ψ̂ r²/d² (repulsive), φ(r) = ψ̂ r²/(r − d)² (attractive).

    φ/s is unbounded at s = 0 (a collision); the gradient uses φ(s)·p_ij/max(s, 1e-12).

    Attributes:
        r: sensing radius [m].
        d: desired distance d_ij ∈ (0, r) [m].
        psi_max: ψ̂ > 0.
    """

    r: float
    d: float
    psi_max: float

    def _clip(self, s):
        return np.clip(np.asarray(s, dtype=float), 0.0, self.r)

    def psi(self, s):
        s = self._clip(s)
        f = (self.d - s) ** 2
        return self.psi_max * f / (self.r * (self.r - s) * s + f)

    def phi(self, s):
        s = self._clip(s)
        r, d = self.r, self.d
        f = (d - s) ** 2
        g = r * (r - s) * s + f
        return -self.psi_max * r * (d - s) * (2.0 * s * (r - s) + (d - s) * (r - 2.0 * s)) / (g * g)

    def phi_over_s(self, s):
        s = np.asarray(s, dtype=float)
        return self.phi(s) / np.maximum(s, _TINY)

    @property
    def phi_hat(self) -> float:
        return _max_abs(self.phi, 0.0, self.r)


@dataclass(frozen=True)
class ObstacleAPF:
    """Obstacle APF (4.33): ψ_o(s) = ψ̂_o (r_o − s)² / r_o² for s ∈ [0, r_o], 0 for s > r_o.

    s is the distance from the agent to its obstacle-induced virtual agent (Lemma 4.3), i.e. to
    the obstacle surface. ψ_o(0) = ψ̂_o, ψ_o(r_o) = 0, φ_o(s) = −2 ψ̂_o (r_o − s)/r_o² ≤ 0
    (repulsive), φ̂_o = 2 ψ̂_o / r_o. Negative s (an agent inside an obstacle) is saturated at 0.

    Attributes:
        r: range r_o [m] (the thesis uses the sensing radius r, (4.27)).
        psi_max: ψ̂_o > 0.
    """

    r: float
    psi_max: float

    def _clip(self, s):
        return np.clip(np.asarray(s, dtype=float), 0.0, self.r)

    def psi(self, s):
        s = self._clip(s)
        return self.psi_max * (self.r - s) ** 2 / self.r**2

    def phi(self, s):
        s = self._clip(s)
        return -2.0 * self.psi_max * (self.r - s) / self.r**2

    @property
    def phi_hat(self) -> float:
        return 2.0 * self.psi_max / self.r
