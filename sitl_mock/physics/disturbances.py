"""Optional disturbances: gusty wind and telemetry noise (seeded, no clock).

Both are plain objects the caller steps with the physics ``dt``; the bank itself stays
deterministic and noise-free.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Wind", "TelemetryNoise"]


class Wind:
    """Mean wind plus gusts: a first-order Gauss-Markov (Ornstein-Uhlenbeck) process per vehicle.

    ``w(t) = mean_ned + g(t)``, ``dg = -g/tau dt + sigma sqrt(2/tau) dW``, so each gust
    component has standard deviation ``sigma_m_s`` and correlation time ``tau_s`` (a simple
    stand-in for the Dryden model). ``sample(dt)`` advances it and returns (n, 3) NED m/s,
    ready for ``bank.step(dt, sp, wind_ned=...)``. ``correlated=True`` gives every vehicle
    the same gust (a fleet in one air mass).
    """

    def __init__(self, n: int, mean_ned=(0.0, 0.0, 0.0), sigma_m_s: float = 1.0,
                 tau_s: float = 2.0, seed: int = 0, correlated: bool = False):
        if sigma_m_s < 0 or not math.isfinite(sigma_m_s):
            raise ValueError(f"Wind.sigma_m_s: must be >= 0, got {sigma_m_s!r}")
        if not (tau_s > 0 and math.isfinite(tau_s)):
            raise ValueError(f"Wind.tau_s: must be > 0, got {tau_s!r}")
        self.n = n
        self.mean = np.broadcast_to(np.asarray(mean_ned, float), (n, 3)).copy()
        self.sigma = float(sigma_m_s)
        self.tau = float(tau_s)
        self.correlated = correlated
        self.rng = np.random.default_rng(seed)
        self.gust = np.zeros((n, 3))
        self._out = np.empty((n, 3))

    def sample(self, dt: float) -> np.ndarray:
        """Advance the gust process by ``dt`` (s); return the wind (n, 3) NED m/s."""
        a = math.exp(-dt / self.tau)
        b = self.sigma * math.sqrt(max(1.0 - a * a, 0.0))
        shape = (1, 3) if self.correlated else (self.n, 3)
        self.gust *= a
        self.gust += b * self.rng.standard_normal(shape)
        np.add(self.mean, self.gust, out=self._out)
        return self._out


class TelemetryNoise:
    """Gaussian measurement noise for telemetry (the endpoint applies it; physics stays clean).

    ``apply(pos, vel)`` returns noisy copies: position with a slowly wandering bias
    (random walk, ``pos_walk_m_s`` m/sqrt(s) stepped by ``dt``) plus white noise
    ``pos_sigma_m``; velocity with white noise ``vel_sigma_m_s``. Shapes (n, 3).
    """

    def __init__(self, n: int, pos_sigma_m: float = 0.02, vel_sigma_m_s: float = 0.02,
                 pos_walk_m_s: float = 0.0, seed: int = 0):
        for name, v in (("pos_sigma_m", pos_sigma_m), ("vel_sigma_m_s", vel_sigma_m_s),
                        ("pos_walk_m_s", pos_walk_m_s)):
            if v < 0 or not math.isfinite(v):
                raise ValueError(f"TelemetryNoise.{name}: must be >= 0, got {v!r}")
        self.n = n
        self.pos_sigma = pos_sigma_m
        self.vel_sigma = vel_sigma_m_s
        self.walk = pos_walk_m_s
        self.rng = np.random.default_rng(seed)
        self.bias = np.zeros((n, 3))

    def apply(self, pos: np.ndarray, vel: np.ndarray, dt: float = 0.0):
        """Return (noisy_pos, noisy_vel) for (n, 3) arrays; ``dt`` advances the bias walk."""
        if self.walk > 0 and dt > 0:
            self.bias += self.walk * math.sqrt(dt) * self.rng.standard_normal(self.bias.shape)
        p = pos + self.bias + self.pos_sigma * self.rng.standard_normal(pos.shape)
        v = vel + self.vel_sigma * self.rng.standard_normal(vel.shape)
        return p, v
