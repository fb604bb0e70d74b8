"""PX4's EKF2 estimate error, as measured on real PX4 SIH: profiles and a seeded, per-vehicle bank.

The physics banks keep the true state; what a vehicle reports and what its own controllers act
on is the *estimate* = truth + error. The error model is fitted to real PX4 SIH flights with
ground truth (``tests/data/px4_sih``, figures in ``docs/px4_reference.md``):

- **velocity error** per NED axis, the sum of two parts. (1) The **tilt part** (north, east):
  PX4's EKF rotates the measured specific force with its own attitude, so its attitude error
  ``delta`` (below) makes it integrate an acceleration error ``R (delta x f_body)`` that the
  vehicle does not have, until GPS fusion pulls the estimate back:
  ``e_tilt' = R (delta x f_body) - b - e_tilt / tilt_fuse_tau_s``, with ``b`` the slow part of
  that acceleration error (a low-pass of time constant ``tilt_bias_tau_s``), which the EKF's
  accelerometer-bias states absorb. Because the attitude loop holds the *estimated* attitude,
  the true tilt is off by ``-delta``: the vehicle really accelerates by ``-R (delta x f_body)``
  and its estimate does not see it (``e_tilt ~ -v_true`` at first), as on PX4 (there the truth
  follows ``-e_vel`` at correlation -0.9). Measured: the same filter applied to PX4's own
  attitude error (``est_euler - truth_euler`` of the 60 s hovers) reproduces PX4's velocity
  error at correlation 0.62-0.87 and explains 40-75 % of its variance
  (``benchmarks/px4/tilt_fit.py``): tau_fuse is that least-squares fit's (1 s; 2 s east with the
  default tuning); tau_bias (10 s) is set by the hovers' 30 s drift, the fit's residual being
  nearly flat in it. (2) The **exogenous part** ``exo_sigma u`` (what the
  tilt part does not explain; the whole error vertically) with ``u = c (z_v - w)``: ``z_v`` a
  first-order Gauss-Markov (Ornstein-Uhlenbeck) process of unit variance and correlation time
  ``vel_tau_s``, ``w`` its first-order low-pass with time constant ``vel_leak_tau_s`` and
  ``c = sqrt((tau + tau_w) / tau_w)`` (unit variance). The low-pass removes the slow part, so
  the error's integral stays bounded (SD ``vel_sigma sqrt(2 tau tau_w)``) as PX4's does (GPS
  fusion): a velocity-zero hover, which integrates ``-e_vel``, drifts as PX4's does over 30 s
  (``vel_tau_s`` and ``tau_w`` set so that the 60 s hovers' drift, estimated-velocity RMS and
  correlation of truth with error are PX4's, ``benchmarks/mock_fidelity.py``; inf = a plain GM
  process). ``vel_sigma`` is PX4's
  measured σ of the whole error: the two parts add up to it in a level hover (``exo_sigma`` is
  what the tilt part, whose variance :meth:`EstimatorProfile.tilt_var_hover` computes, leaves);
- **position error** per axis: ``pos_sigma (rho e_vel / vel_sigma + sqrt(1 - rho^2) z_p)``, with ``z_p`` an
  independent unit GM process of correlation time ``pos_tau_p`` chosen so that the sum's integral
  time scale is the measured ``pos_tau_s`` (``rho^2 vel_tau + (1 - rho^2) pos_tau_p = pos_tau``),
  or, where that misses, fitted to PX4's error directly (``pos_indep_tau_s``): tuned, the rule
  gave the east part 0.2 s, so the mock's east position error lost 60 % of its correlation in
  0.5 s (PX4: 12 %) and its fast part (the error minus its 2 s running mean) was twice PX4's
  (0.043 vs 0.021 m); 2.0 s gives 0.024 m and PX4's autocorrelation at 0.5-1 s (0.80 / 0.60 vs
  0.88 / 0.58; ``benchmarks/mock_fidelity.py``, "pos fast"). The default tuning's fast part is
  still 2-3x PX4's (the copy of its faster velocity error), not refitted.
  It is bounded (GPS fusion keeps the estimate on the truth) and correlated with the velocity
  error (measured zero-lag correlation ``rho``: 0.68 tuned, 0.84 px4-default). On the axes
  where ``pos_int_tau_s`` is given, its correlated part is the leaky integral ``I`` of the
  velocity error (``I' = e_vel - I / tau_i``) over its stationary SD instead of a copy of
  ``e_vel``: the default tuning's vertical (tau_i 2 s), where the copy moved the position with
  the velocity error at once (p_hat - int v_hat over 1 s 0.23 m against PX4's 0.13, in-hover
  corr(e_p, e_v) 0.97 against 0.70, a position hold's estimate 0.21 m RMS off its setpoint
  against 0.13) and the integral gives PX4's (0.126, 0.71, 0.13 m); and the tuned vertical (tau_i
  1 s), where the copy made the position error's fast part twice PX4's (0.040 vs 0.020 m) and
  p_hat - int v_hat over 1 s 0.14 m against 0.105: in flight, holding altitude with fleetctl's
  P loop (the shipped missions, tuned PX4 SIH's tlogs, ``benchmarks/px4/cruise_vertical.py``),
  the copy made the estimated vertical velocity miss its setpoint by 0.086-0.088 m/s RMS (PX4
  0.051-0.054) and the vertical inconsistency 0.133-0.144 m (PX4 0.096-0.113); the integral
  brings both near PX4's (docs/mock_fidelity.md; in hover corr(e_p, e_v) 0.59-0.63 against
  PX4's 0.70, and the 60 s hovers' σ 0.118 against 0.134 m: its slow part outlasts them);
- **origin offset**: each vehicle's EKF origin (GPS_GLOBAL_ORIGIN) is off its true start point
  by a constant N(0, ``origin_sigma``) per axis, drawn at boot;
- **attitude error**: GM roll / pitch / yaw errors (body axes) of ``att_sigma_rad`` and
  ``att_tau_s`` (SD and GM-fit tau of ``est_euler - truth_euler`` in the 60 s hovers, median over
  the flights; the vehicles face north, so roll tilts east); reported in ATTITUDE and acted on
  by the attitude loop, so the true thrust axis is off by it (what makes acceleration-only
  setpoints wander, as on PX4);
- **hover-thrust belief**: a per-vehicle relative error N(``hover_err_mean``,
  ``hover_err_sigma``) of the thrust the controller takes for hover. Velocity control absorbs it
  (vertical integrator); acceleration-only setpoints, where PX4 has no altitude loop, climb or
  sink with it (PX4 SIH climbed 1-3 m in 14 s of acceleration setpoints).

Seeding: vehicle ``i`` of a bank with seed ``s`` draws from ``numpy.random.default_rng([s, i])``,
so its errors do not depend on how many vehicles fly, differ between vehicles and between seeds
(like PX4 runs at different arming times) and repeat for a given seed. Noise is drawn per
vehicle in blocks of :data:`BLOCK_STEPS` steps (one generator call per vehicle per block).

**A shared realisation** (``shared`` > 0, off by default): PX4 SIH seeds its noise generator
with a constant, so every instance of a SITL fleet draws the *same* sensor noise as a function of
its time since boot, and its EKF error is nearly a function of that noise alone. Measured in the
leader-flock flights (12 runs of 5 instances booted 3 s apart, ``benchmarks/px4/fly.py``): the
velocity errors of two instances at the same wall time are uncorrelated (|r| < 0.1), but
instance ``j``'s error is instance ``i``'s delayed by their boot offset (3.2-3.3 s per instance)
at correlation 0.92 within groups of instances and 0.54 across them, 0.70 over all pairs. A real
fleet's vehicles have independent noise (the default). With ``shared = kappa`` every unit noise
of vehicle ``g`` (fleet index) is ``sqrt(kappa) S(k - g L) + sqrt(1 - kappa) n_g(k)``: ``S`` one
stream of the fleet (drawn per block from ``default_rng([s, 0x5348, block])``), ``L`` the boot
stagger ``stagger_s`` in steps, ``n_g`` the vehicle's own; so two vehicles' error processes are
``stagger_s`` apart and correlated ``kappa`` at that delay, as PX4's. The error states are first
run through :data:`SHARED_WARMUP_S` s of the stream (level and still, as before take-off) so that
they start on it. Origins and hover-thrust beliefs stay per vehicle (PX4's differ too).

The profile ``ideal`` has no error at all (the estimate is the truth, every origin the start
point): the mock's old exact behaviour, for tests that need exact states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ._math import _JIT, G, quat_to_rot

__all__ = ["EstimatorProfile", "PROFILES", "PROFILE_NAMES", "DEFAULT_PROFILE", "EstimatorBank",
           "profile"]

BLOCK_STEPS = 256  # steps of noise drawn per vehicle at once
SHARED_WARMUP_S = 60.0   # s of the shared stream run through before the first step (shared > 0)
_SHARED_TAG = 0x5348     # the shared stream's generator key ([seed, tag, block])
_BLOCK_BASE = 1 << 40    # block numbers offset to stay non-negative (the warm-up reads before 0)


@dataclass(frozen=True)
class EstimatorProfile:
    """Estimate-error statistics per NED axis (N, E, D). Units m, m/s, s, rad."""

    name: str
    pos_sigma: tuple = (0.0, 0.0, 0.0)
    pos_tau_s: tuple = (1.0, 1.0, 1.0)
    vel_sigma: tuple = (0.0, 0.0, 0.0)
    vel_tau_s: tuple = (1.0, 1.0, 1.0)
    rho: float = 0.0
    vel_leak_tau_s: tuple = (np.inf, np.inf, np.inf)
    hover_err_mean: float = 0.0
    hover_err_sigma: float = 0.0
    origin_sigma: tuple = (0.0, 0.0, 0.0)
    att_sigma_rad: tuple = (0.0, 0.0, 0.0)
    att_tau_s: tuple = (3.0, 3.0, 3.0)
    tilt_fuse_tau_s: tuple = (0.0, 0.0, 0.0)      # 0 = no tilt part on that axis
    tilt_bias_tau_s: tuple = (np.inf, np.inf, np.inf)
    pos_indep_tau_s: tuple = (np.nan, np.nan, np.nan)  # NaN: from pos_tau_s (see pos_tau_p)
    pos_int_tau_s: tuple = (np.nan, np.nan, np.nan)    # NaN: the rho part copies e_vel (see int_sigma)

    @property
    def ideal(self) -> bool:
        return not (any(self.pos_sigma) or any(self.vel_sigma) or any(self.origin_sigma)
                    or any(self.att_sigma_rad) or self.hover_err_mean or self.hover_err_sigma)

    @property
    def pos_tau_p(self) -> np.ndarray:
        """(3,) s: correlation time of the independent part of the position error:
        ``pos_indep_tau_s`` on the axes where it was fitted, else solved from ``pos_tau_s``
        (module docstring)."""
        r2 = self.rho * self.rho
        tp = np.asarray(self.pos_tau_s, float)
        tv = np.asarray(self.vel_tau_s, float)
        rule = tp if r2 >= 1.0 else np.maximum((tp - r2 * tv) / (1.0 - r2), 0.1)
        fitted = np.asarray(self.pos_indep_tau_s, float)
        return np.where(np.isnan(fitted), rule, fitted)

    @property
    def exo_sigma(self) -> np.ndarray:
        """(3,) m/s: σ of the exogenous part of the velocity error, what the tilt part leaves of
        ``vel_sigma`` in a level hover (so the whole error's stationary σ is ``vel_sigma``)."""
        return np.sqrt(np.maximum(np.square(np.asarray(self.vel_sigma, float)) - self.tilt_var_hover(), 0.0))

    @property
    def pos_int(self) -> np.ndarray:
        """(3,) bool: axes whose position error's correlated part is the leaky integral of the
        velocity error (``pos_int_tau_s`` given) instead of a scaled copy of it."""
        return ~np.isnan(np.asarray(self.pos_int_tau_s, float))

    def int_sigma(self) -> np.ndarray:
        """(3,) m: stationary SD of the leaky integral (time constant ``pos_int_tau_s``) of the
        exogenous velocity error, per axis where it is on (1 elsewhere): the exogenous part's
        spectrum (unit GM z of ``vel_tau_s`` minus its low-pass of ``vel_leak_tau_s``) through
        ``tau_i / (1 + i w tau_i)``, integrated numerically. Only on axes without a tilt part."""
        out = np.ones(3)
        w = np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 20000)])  # rad/s
        for k in np.flatnonzero(self.pos_int):
            if self.tilt_fuse_tau_s[k] > 0:
                raise ValueError(f"estimator profile {self.name}: pos_int_tau_s on axis {'NED'[k]}, which has a tilt part")
            ti, tv, tw = float(self.pos_int_tau_s[k]), float(self.vel_tau_s[k]), float(self.vel_leak_tau_s[k])
            c2 = (tv + tw) / tw if math.isfinite(tw) else 1.0
            psd = 2.0 * tv / (1.0 + (w * tv) ** 2) * c2 * float(self.exo_sigma[k]) ** 2
            if math.isfinite(tw):
                psd = psd * (w * tw) ** 2 / (1.0 + (w * tw) ** 2)
            y = psd * ti * ti / (1.0 + (w * ti) ** 2)
            out[k] = math.sqrt(0.5 * float(np.sum((y[1:] + y[:-1]) * np.diff(w))) / math.pi)
        return out

    def tilt_var_hover(self) -> np.ndarray:
        """(3,) (m/s)^2: stationary variance of the tilt part in a level hover (N from the pitch
        error, E from the roll error; the GM attitude error's spectrum through the bias high-pass
        and the fusion low-pass, integrated numerically)."""
        out = np.zeros(3)
        if not self.tilt:
            return out
        w = np.concatenate([[0.0], np.geomspace(1e-5, 1e3, 20000)])  # rad/s
        for k, j in ((0, 1), (1, 0)):
            tf, tb = self.tilt_fuse_tau_s[k], self.tilt_bias_tau_s[k]
            sa, ta = G * self.att_sigma_rad[j], self.att_tau_s[j]
            if tf <= 0.0 or sa == 0.0:
                continue
            psd = 2.0 * sa * sa * ta / (1.0 + (w * ta) ** 2)          # two-sided, per rad/s
            h2 = tf * tf / (1.0 + (w * tf) ** 2)
            if math.isfinite(tb):
                h2 = h2 * (w * tb) ** 2 / (1.0 + (w * tb) ** 2)
            y = psd * h2
            out[k] = 0.5 * float(np.sum((y[1:] + y[:-1]) * np.diff(w))) / math.pi  # (1/2pi) 2 int_0^inf
        return out

    @property
    def tilt(self) -> bool:
        return any(t > 0 for t in self.tilt_fuse_tau_s) and any(self.att_sigma_rad)


_D = math.radians
#: origin offsets over 161 PX4 SIH boots, both tunings (no tuning or place dependence measured)
_ORIGIN_SIGMA = (0.195, 0.125, 0.347)
#: hover-thrust belief: fitted to the climb of PX4 SIH's acceleration-only flights (acc_step)
HOVER_ERR_MEAN = 0.017
HOVER_ERR_SIGMA = 0.0045

PROFILES = {
    # EKF2_ACC_NOISE 1.0, EKF2_GYR_NOISE 0.09: 12 x 60 s hovers, median sigma, pooled tau
    "tuned": EstimatorProfile(
        "tuned", pos_sigma=(0.044, 0.065, 0.131), pos_tau_s=(3.9, 1.5, 5.9),
        vel_sigma=(0.054, 0.135, 0.110), vel_tau_s=(3.0, 3.0, 3.5), rho=0.68,
        tilt_fuse_tau_s=(1.0, 1.0, 0.0), tilt_bias_tau_s=(10.0, 10.0, np.inf),
        pos_indep_tau_s=(np.nan, 2.0, np.nan),   # E fitted (above); N, D from the pos_tau_s rule
        pos_int_tau_s=(np.nan, np.nan, 1.0),     # D: an integral of e_vel, not a copy (above)
        vel_leak_tau_s=(15.0, 15.0, 5.3), hover_err_mean=HOVER_ERR_MEAN, hover_err_sigma=HOVER_ERR_SIGMA,
        origin_sigma=_ORIGIN_SIGMA, att_sigma_rad=(_D(0.62), _D(0.28), _D(0.75)), att_tau_s=(1.5, 1.3, 18.8)),
    # PX4 out of the box (EKF2_ACC_NOISE 0.35, EKF2_GYR_NOISE 0.015)
    "px4-default": EstimatorProfile(
        "px4-default", pos_sigma=(0.097, 0.222, 0.268), pos_tau_s=(7.8, 5.1, 22.7),
        vel_sigma=(0.131, 0.314, 0.156), vel_tau_s=(8.0, 6.0, 6.8), rho=0.84,
        tilt_fuse_tau_s=(1.0, 2.0, 0.0), tilt_bias_tau_s=(10.0, 10.0, np.inf),
        pos_int_tau_s=(np.nan, np.nan, 2.0),     # D: an integral of e_vel, not a copy (above)
        vel_leak_tau_s=(10.0, 10.0, 4.8), hover_err_mean=HOVER_ERR_MEAN, hover_err_sigma=HOVER_ERR_SIGMA,
        origin_sigma=_ORIGIN_SIGMA, att_sigma_rad=(_D(1.09), _D(0.85), _D(2.07)), att_tau_s=(4.4, 23.1, 11.9)),
    "ideal": EstimatorProfile("ideal"),
}
PROFILE_NAMES = tuple(PROFILES)
DEFAULT_PROFILE = "tuned"


def profile(p) -> EstimatorProfile:
    """An :class:`EstimatorProfile` from itself or a name of :data:`PROFILES` (ValueError else)."""
    if isinstance(p, EstimatorProfile):
        return p
    if p is None:
        return PROFILES[DEFAULT_PROFILE]
    try:
        return PROFILES[str(p)]
    except KeyError:
        raise ValueError(f"estimator: unknown profile {p!r}, expected one of "
                         f"{', '.join(PROFILE_NAMES)}") from None


@njit(**_JIT)
def _gm_step(z, w, a, b, aw, noise, c, sexo, svel, spos, satt, rho, rho_c, quat, acc, tilt,
             etilt, bias, ab, af, gf, inton, iint, ai, gi, sint, pos_err, vel_err, att_err):
    """One step of every error state, in place, and the outputs.

    z (n, 9) unit GM states (exact step), w (n, 3) the low-pass of z_v; the tilt part (if
    ``tilt``): quat (n, 4) true attitude body FRD -> NED, acc (n, 3) true NED acceleration
    (m/s^2), etilt (n, 3) the tilt part of the velocity error (NED m/s), bias (n, 3) the slow
    part of the EKF's acceleration error (m/s^2); ab, af, gf (3,): the bias low-pass's step
    gain, the fusion decay and the input gain (exact for an input constant over the step).
    On the axes ``inton`` (3,) bool, iint (n, 3) is the leaky integral of the velocity error
    (decay ai, input gain gi), and the position error's correlated part is iint / sint.
    """
    n = z.shape[0]
    R = np.empty((3, 3))
    for i in range(n):
        for j in range(9):
            z[i, j] = a[j] * z[i, j] + b[j] * noise[i, j]
        for k in range(3):
            att_err[i, k] = satt[k] * z[i, 6 + k]
        e0 = 0.0
        e1 = 0.0
        e2 = 0.0
        if tilt:
            quat_to_rot(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], R)
            # specific force in NED and body (what the accelerometer measures)
            fn0, fn1, fn2 = acc[i, 0], acc[i, 1], acc[i, 2] - G
            fb0 = R[0, 0] * fn0 + R[1, 0] * fn1 + R[2, 0] * fn2
            fb1 = R[0, 1] * fn0 + R[1, 1] * fn1 + R[2, 1] * fn2
            fb2 = R[0, 2] * fn0 + R[1, 2] * fn1 + R[2, 2] * fn2
            d0, d1, d2 = att_err[i, 0], att_err[i, 1], att_err[i, 2]
            c0 = d1 * fb2 - d2 * fb1          # delta x f_body
            c1 = d2 * fb0 - d0 * fb2
            c2 = d0 * fb1 - d1 * fb0
            g0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
            g1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
            g2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
            bias[i, 0] += ab[0] * (g0 - bias[i, 0])
            bias[i, 1] += ab[1] * (g1 - bias[i, 1])
            bias[i, 2] += ab[2] * (g2 - bias[i, 2])
            e0 = af[0] * etilt[i, 0] + gf[0] * (g0 - bias[i, 0])
            e1 = af[1] * etilt[i, 1] + gf[1] * (g1 - bias[i, 1])
            e2 = af[2] * etilt[i, 2] + gf[2] * (g2 - bias[i, 2])
            etilt[i, 0] = e0
            etilt[i, 1] = e1
            etilt[i, 2] = e2
        for k in range(3):
            w[i, k] += aw[k] * (z[i, k] - w[i, k])
        ve = (e0, e1, e2)
        for k in range(3):
            ev = sexo[k] * c[k] * (z[i, k] - w[i, k]) + ve[k]
            vel_err[i, k] = ev
            if inton[k]:
                iint[i, k] = ai[k] * iint[i, k] + gi[k] * ev
                base = iint[i, k] / sint[k]
            else:
                base = ev / svel[k]
            pos_err[i, k] = spos[k] * (rho * base + rho_c * z[i, 3 + k])


class EstimatorBank:
    """Estimate errors of n vehicles, stepped with the physics ``dt``.

    After :meth:`step`: ``pos_err`` (n, 3) NED m and ``vel_err`` (n, 3) NED m/s (estimate -
    truth), ``att_err`` (n, 3) roll / pitch / yaw error rad; ``origin_offset`` (n, 3) NED m
    (EKF origin - true start point), constant. The ``ideal`` profile keeps everything zero and
    costs nothing. ``seed`` and ``first`` (index of vehicle 0 in the fleet) select each
    vehicle's generator ``default_rng([seed, first + i])``.
    """

    def __init__(self, n: int, prof="tuned", seed: int = 0, first: int = 0, shared: float = 0.0,
                 stagger_s: float = 3.3):
        self.n = int(n)
        self.profile = profile(prof)
        if not (0.0 <= float(shared) <= 1.0):
            raise ValueError(f"estimator shared: expected a fraction within 0..1, got {shared!r}")
        if not (math.isfinite(float(stagger_s)) and float(stagger_s) >= 0.0):
            raise ValueError(f"estimator stagger_s: expected a finite number of seconds >= 0, got {stagger_s!r}")
        self.shared = float(shared)
        self.stagger_s = float(stagger_s)
        self.pos_err = np.zeros((self.n, 3))
        self.vel_err = np.zeros((self.n, 3))
        self.att_err = np.zeros((self.n, 3))
        self.hover_err = np.zeros(self.n)
        self.origin_offset = np.zeros((self.n, 3))
        self.active = not self.profile.ideal and self.n > 0
        if not self.active:
            return
        P = self.profile
        self._seed = int(seed) & 0xFFFFFFFF
        self._rngs = [np.random.default_rng([self._seed, first + i]) for i in range(self.n)]
        first_draw = np.array([g.standard_normal(16) for g in self._rngs])
        self._fleet_index = first + np.arange(self.n)
        self._shared_blocks: dict[int, np.ndarray] = {}
        self._kabs = 0               # absolute step index (the warm-up runs it from below 0)
        self._warm = self.shared == 0.0
        self.origin_offset[:] = first_draw[:, 0:3] * np.asarray(P.origin_sigma)
        self.hover_err[:] = P.hover_err_mean + P.hover_err_sigma * first_draw[:, 3]
        # unit-variance states: z_v (3), z_p (3), z_att (3), started in their stationary law;
        # w (3), the low-pass of z_v, started in its own (variance tau / (tau + tau_w), correlated)
        self._z = first_draw[:, 4:13].copy()
        if self.shared:  # start near each other (the warm-up puts them on the stream)
            z0 = np.random.default_rng([self._seed, _SHARED_TAG]).standard_normal(9)
            self._z = math.sqrt(self.shared) * z0 + math.sqrt(1.0 - self.shared) * self._z
        tv = np.asarray(P.vel_tau_s, float)
        tw = np.asarray(P.vel_leak_tau_s, float)
        self._leak = np.isfinite(tw)
        tw_f = np.where(self._leak, tw, 1.0)
        self._tw = tw_f
        k = np.where(self._leak, tv / (tv + tw_f), 0.0)   # var(w) = cov(z, w)
        self._w = k * self._z[:, 0:3] + np.sqrt(np.maximum(k - k * k, 0.0)) * first_draw[:, 13:16]
        self._c = np.where(self._leak, np.sqrt((tv + tw_f) / tw_f), 1.0)
        self._tau = np.concatenate([np.asarray(P.vel_tau_s, float), P.pos_tau_p,
                                    np.asarray(P.att_tau_s, float)])
        self._dt = None
        self._block = None
        self._k = BLOCK_STEPS
        self._spos = np.asarray(P.pos_sigma, float)
        self._svel = np.asarray(P.vel_sigma, float)
        self._satt = np.asarray(P.att_sigma_rad, float)
        self._sexo = P.exo_sigma
        self._svel_n = np.where(self._svel > 0.0, self._svel, 1.0)  # normalises e_vel for pos_err
        self._rho = float(P.rho)
        self._rho_c = math.sqrt(max(1.0 - self._rho ** 2, 0.0))
        # the position error's correlated part as a leaky integral of the velocity error (where
        # pos_int_tau_s is given): started in its stationary SD; the 3 extra draws are made only
        # then, so the other profiles' noise streams stay as they were
        self._inton = P.pos_int
        self._ti = np.where(self._inton, np.nan_to_num(np.asarray(P.pos_int_tau_s, float), nan=1.0), 1.0)
        self._sint = P.int_sigma()
        self._int = np.zeros((self.n, 3))
        if self._inton.any():
            extra = np.array([g.standard_normal(3) for g in self._rngs])
            self._int[:] = np.where(self._inton, extra * self._sint, 0.0)
        # the tilt part: its state, the slow part of its input (set at the first step), gains
        self._tilt = P.tilt
        self.vel_err_tilt = np.zeros((self.n, 3))
        self._bias = np.zeros((self.n, 3))
        self._tf = np.asarray(P.tilt_fuse_tau_s, float)
        self._tb = np.asarray(P.tilt_bias_tau_s, float)
        self._bias_set = False
        self._level_quat = np.zeros((self.n, 4))
        self._level_quat[:, 0] = 1.0
        self._still = np.zeros((self.n, 3))
        self._outputs()

    def _outputs(self) -> None:
        z = self._z
        np.multiply(self._c * (z[:, 0:3] - self._w), self._sexo, out=self.vel_err)
        self.vel_err += self.vel_err_tilt
        base = np.where(self._inton, self._int / self._sint, self.vel_err / self._svel_n)
        np.multiply(self._rho * base + self._rho_c * z[:, 3:6], self._spos, out=self.pos_err)
        np.multiply(z[:, 6:9], self._satt, out=self.att_err)

    def _shared_block(self, b: int) -> np.ndarray:
        """(BLOCK_STEPS, 9) block ``b`` of the fleet's shared unit-noise stream (cached)."""
        blk = self._shared_blocks.get(b)
        if blk is None:
            blk = np.random.default_rng([self._seed, _SHARED_TAG, b + _BLOCK_BASE]).standard_normal((BLOCK_STEPS, 9))
            self._shared_blocks[b] = blk
        return blk

    def _draw_block(self) -> np.ndarray:
        """(BLOCK_STEPS, n, 9) unit noise of the next block: each vehicle's own, mixed with the
        shared stream at its boot delay when ``shared`` > 0."""
        own = np.stack([g.standard_normal((BLOCK_STEPS, 9)) for g in self._rngs], axis=1)
        if not self.shared:
            return np.ascontiguousarray(own)
        lag = int(round(self.stagger_s / self._dt)) * self._fleet_index
        start = self._kabs - lag                     # (n,) shared index of each vehicle's first step
        sh = np.empty_like(own)
        for i, s0 in enumerate(start):
            b0 = int(s0 // BLOCK_STEPS)
            off = int(s0 - b0 * BLOCK_STEPS)
            two = np.concatenate([self._shared_block(b0), self._shared_block(b0 + 1)])
            sh[:, i] = two[off:off + BLOCK_STEPS]
        low = int((start.min()) // BLOCK_STEPS)
        for b in [b for b in self._shared_blocks if b < low]:
            del self._shared_blocks[b]
        return np.ascontiguousarray(math.sqrt(self.shared) * sh + math.sqrt(1.0 - self.shared) * own)

    def step(self, dt: float, quat=None, acc_ned=None) -> None:
        """Advance every error process by ``dt`` s (exact GM discretisation).

        ``quat`` (n, 4) wxyz body FRD -> NED and ``acc_ned`` (n, 3) m/s^2 are the vehicles' true
        attitude and acceleration, what the tilt part of the velocity error is made from; None:
        level and still (a hovering vehicle). With ``shared`` > 0 the first call first runs the
        errors through :data:`SHARED_WARMUP_S` s of the shared stream, level and still.
        """
        if not self.active:
            return
        if not self._warm:
            self._warm = True
            self._setup(dt)
            steps = int(round(SHARED_WARMUP_S / dt))
            self._kabs = -steps
            self._k = BLOCK_STEPS
            for _ in range(steps):
                self.step(dt)
        if dt != self._dt:
            self._setup(dt)
        if self._k >= BLOCK_STEPS:
            self._block = self._draw_block()
            self._k = 0
        ab = self._ab
        if not self._bias_set:  # start with the slow part equal to the input: no start transient
            ab = np.where(np.isfinite(self._tb), 1.0, 0.0)
            self._bias_set = True
        _gm_step(self._z, self._w, self._a, self._b, self._aw, self._block[self._k], self._c,
                 self._sexo, self._svel_n, self._spos, self._satt, self._rho, self._rho_c,
                 self._level_quat if quat is None else quat,
                 self._still if acc_ned is None else acc_ned, self._tilt, self.vel_err_tilt,
                 self._bias, ab, self._af, self._gf, self._inton, self._int, self._ai, self._gi,
                 self._sint, self.pos_err, self.vel_err, self.att_err)
        self._k += 1
        self._kabs += 1

    def _setup(self, dt: float) -> None:
        """The exact discretisation's gains for step ``dt``."""
        if dt != self._dt:
            self._dt = dt
            self._a = np.exp(-dt / self._tau)
            self._b = np.sqrt(1.0 - self._a * self._a)
            self._aw = np.where(self._leak, 1.0 - np.exp(-dt / self._tw), 0.0)
            on = self._tf > 0.0
            tf = np.where(on, self._tf, 1.0)
            self._af = np.where(on, np.exp(-dt / tf), 0.0)
            self._gf = np.where(on, tf * (1.0 - self._af), 0.0)
            self._ab = np.where(np.isfinite(self._tb), 1.0 - np.exp(-dt / self._tb), 0.0)
            self._ai = np.exp(-dt / self._ti)
            self._gi = self._ti * (1.0 - self._ai)
