"""Differential-drive rover bank (thesis 2.10) with point-of-interest control (2.13)-(2.17).

State per rover: wheel-axis centre r = (r_x, r_y) (north, east, m), heading theta (rad, the
NED yaw), forward speed nu (m/s) and turn rate omega (rad/s); inputs: force F (N) and torque
tau (N m):  r_dot = nu (cos theta, sin theta), theta_dot = omega, nu_dot = F/m,
omega_dot = tau/J  (2.10).

The point of interest p = r + d (cos theta, sin theta) (2.13) has relative degree two; solving
(2.15) for (F, tau) given a desired POI acceleration u gives the feedback linearisation

    [F, tau] = M(theta)^-1 (u - b(theta, nu, omega)),
    M^-1 = [[m cos, m sin], [-(J/d) sin, (J/d) cos]],
    b = (-nu omega sin - d omega^2 cos,  nu omega cos - d omega^2 sin),

after which p_ddot = u: the double integrator (2.17). u comes from the Setpoints as for a
quadrotor, in 2-D (north, east): u = vel_p (v_sp - p_dot) + a_ff with
v_sp = pos_p (p_sp - p) + v_ff; or u = a_sp alone. |v_sp| <= speed_max, |u| <= acc_max, and
|F|, |tau| are clamped (so p_ddot = u only holds inside these limits).

The bank reports the **point of interest** as ``pos_ned`` / ``vel_ned`` / ``acc_ned`` (the
controlled point, the one a fleet controller sees), with down = the spawn's ground level;
``center_ned`` and ``heading`` give the wheel-axis centre and theta.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._math import _JIT, clamp
from .params import RoverParams
from .quad import _as_n3
from .setpoints import Setpoints

__all__ = ["RoverBank"]

(R_MASS, R_J, R_D, R_FMAX, R_TMAX, R_VMAX, R_AMAX, R_PP, R_VP, R_DAMP, R_BAT) = range(11)
assert len(RoverParams._kernel_fields) == 11


@njit(**_JIT)
def rover_step_kernel(dt, P, state, poi_acc, armed, battery, effort, sp_pos, sp_vel, sp_acc):
    """Advance every rover by ``dt`` in place.

    state (n, 5) = [r_x, r_y, theta, nu, omega]; poi_acc (n, 2) out; effort (n,) out |F|/F_max.
    """
    n = state.shape[0]
    for i in range(n):
        m = P[R_MASS, i]
        J = P[R_J, i]
        d = P[R_D, i]
        rx, ry, th, nu, om = state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4]
        c = math.cos(th)
        s = math.sin(th)
        px = rx + d * c
        py = ry + d * s
        vx = nu * c - d * om * s
        vy = nu * s + d * om * c
        if armed[i]:
            # desired POI velocity
            vsx = sp_vel[i, 0]
            vsy = sp_vel[i, 1]
            ex = sp_pos[i, 0] - px
            ey = sp_pos[i, 1] - py
            if math.isfinite(ex) and math.isfinite(ey):
                vsx = ex * P[R_PP, i] + (vsx if math.isfinite(vsx) else 0.0)
                vsy = ey * P[R_PP, i] + (vsy if math.isfinite(vsy) else 0.0)
            ux = 0.0
            uy = 0.0
            if math.isfinite(vsx) and math.isfinite(vsy):
                vn = math.hypot(vsx, vsy)
                if vn > P[R_VMAX, i]:
                    vsx = vsx / vn * P[R_VMAX, i]
                    vsy = vsy / vn * P[R_VMAX, i]
                ux = P[R_VP, i] * (vsx - vx)
                uy = P[R_VP, i] * (vsy - vy)
            if math.isfinite(sp_acc[i, 0]) and math.isfinite(sp_acc[i, 1]):
                ux += sp_acc[i, 0]
                uy += sp_acc[i, 1]
            un = math.hypot(ux, uy)
            if un > P[R_AMAX, i]:
                ux = ux / un * P[R_AMAX, i]
                uy = uy / un * P[R_AMAX, i]
            # feedback linearisation of (2.15)
            bx = -nu * om * s - d * om * om * c
            by = nu * om * c - d * om * om * s
            wx_ = ux - bx
            wy_ = uy - by
            F = m * (c * wx_ + s * wy_)
            tau = (J / d) * (-s * wx_ + c * wy_) if d != 0.0 else 0.0
        else:
            F = -m * P[R_DAMP, i] * nu
            tau = -J * P[R_DAMP, i] * om
        F = clamp(F, -P[R_FMAX, i], P[R_FMAX, i])
        tau = clamp(tau, -P[R_TMAX, i], P[R_TMAX, i])
        # resulting POI acceleration (2.15) with the applied inputs
        poi_acc[i, 0] = -nu * om * s - d * om * om * c + c * F / m - d * s * tau / J
        poi_acc[i, 1] = nu * om * c - d * om * om * s + s * F / m + d * c * tau / J
        effort[i] = abs(F) / P[R_FMAX, i] if P[R_FMAX, i] > 0.0 else 0.0
        # integrate (2.10), semi-implicit Euler
        nu += F / m * dt
        om += tau / J * dt
        if not armed[i] and abs(nu) < 1e-3 and abs(om) < 1e-3:
            nu = 0.0
            om = 0.0
        th = th + om * dt
        th = (th + math.pi) % (2.0 * math.pi) - math.pi
        rx += nu * math.cos(th) * dt
        ry += nu * math.sin(th) * dt
        state[i, 0], state[i, 1], state[i, 2], state[i, 3], state[i, 4] = rx, ry, th, nu, om
        if armed[i] and P[R_BAT, i] > 0.0:
            battery[i] = max(0.0, battery[i] - dt * (0.1 + effort[i]) / P[R_BAT, i])


class RoverBank:
    """n differential-drive rovers stepped together (no I/O, no clock; deterministic).

    Same Setpoints as :class:`QuadBank` (north/east components only; down and yaw ignored).
    Attributes mirror QuadBank: ``pos_ned`` / ``vel_ned`` / ``acc_ned`` (n, 3) of the point
    of interest (down = ground), ``quat`` (n, 4) yaw-only wxyz, ``omega`` (n, 3) body rates,
    ``euler`` (n, 3), ``landed`` (always True), ``thrust`` (|F|/F_max), ``battery_remaining``,
    ``armed`` (settable); plus ``center_ned`` (n, 3), ``heading`` (n,), ``speed`` (n,).
    The POI starts at ``spawn_ned`` with heading ``yaw0`` (default 0 = north).
    """

    def __init__(self, n: int, params: RoverParams | None = None, spawn_ned=None, seed: int = 0,
                 yaw0=None):
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"RoverBank.n: expected a non-negative integer, got {n!r}")
        self.n = int(n)
        self.params = params if params is not None else RoverParams()
        spawn = np.zeros((self.n, 3)) if spawn_ned is None else _as_n3("spawn_ned", spawn_ned, self.n)
        self.rng = np.random.default_rng(seed)
        self.spawn_ned = spawn.copy()
        self.ground = spawn[:, 2].copy()
        self._P = np.empty((len(RoverParams._kernel_fields), self.n))
        self.params.pack(self.n, self._P)
        if np.any(self._P[R_D] == 0.0):
            raise ValueError("RoverParams.poi_distance_m: must be non-zero (POI control needs d != 0)")
        yaw = np.zeros(self.n) if yaw0 is None else np.broadcast_to(np.asarray(yaw0, float), (self.n,))
        d = self._P[R_D]
        self._state = np.zeros((self.n, 5))
        self._state[:, 0] = spawn[:, 0] - d * np.cos(yaw)
        self._state[:, 1] = spawn[:, 1] - d * np.sin(yaw)
        self._state[:, 2] = yaw
        self._poi_acc = np.zeros((self.n, 2))
        self._effort = np.zeros(self.n)
        self._armed = np.zeros(self.n, dtype=bool)
        self.battery_remaining = np.ones(self.n)
        self.landed = np.ones(self.n, dtype=bool)

    @property
    def armed(self) -> np.ndarray:
        return self._armed

    @armed.setter
    def armed(self, value) -> None:
        self._armed[:] = np.broadcast_to(np.asarray(value, dtype=bool), (self.n,))

    @property
    def heading(self) -> np.ndarray:
        return self._state[:, 2].copy()

    @property
    def speed(self) -> np.ndarray:
        return self._state[:, 3].copy()

    @property
    def center_ned(self) -> np.ndarray:
        out = np.zeros((self.n, 3))
        out[:, :2] = self._state[:, :2]
        out[:, 2] = self.ground
        return out

    @property
    def pos_ned(self) -> np.ndarray:
        d = self._P[R_D]
        th = self._state[:, 2]
        out = np.empty((self.n, 3))
        out[:, 0] = self._state[:, 0] + d * np.cos(th)
        out[:, 1] = self._state[:, 1] + d * np.sin(th)
        out[:, 2] = self.ground
        return out

    @property
    def vel_ned(self) -> np.ndarray:
        d = self._P[R_D]
        th, nu, om = self._state[:, 2], self._state[:, 3], self._state[:, 4]
        out = np.zeros((self.n, 3))
        out[:, 0] = nu * np.cos(th) - d * om * np.sin(th)
        out[:, 1] = nu * np.sin(th) + d * om * np.cos(th)
        return out

    @property
    def acc_ned(self) -> np.ndarray:
        out = np.zeros((self.n, 3))
        out[:, :2] = self._poi_acc
        return out

    @property
    def quat(self) -> np.ndarray:
        th = self._state[:, 2]
        q = np.zeros((self.n, 4))
        q[:, 0] = np.cos(0.5 * th)
        q[:, 3] = np.sin(0.5 * th)
        return q

    @property
    def omega(self) -> np.ndarray:
        out = np.zeros((self.n, 3))
        out[:, 2] = self._state[:, 4]
        return out

    @property
    def euler(self) -> np.ndarray:
        out = np.zeros((self.n, 3))
        out[:, 2] = self._state[:, 2]
        return out

    @property
    def thrust(self) -> np.ndarray:
        return self._effort.copy()

    def reset_integrators(self, mask=None) -> None:
        """No integrators in the rover loop; present for API symmetry with QuadBank."""

    def step(self, dt: float, sp: Setpoints, wind_ned=None) -> None:
        """Advance by ``dt`` seconds; ``wind_ned`` is accepted and ignored (ground vehicle)."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"RoverBank.step: dt must be a positive finite number, got {dt!r}")
        n = self.n
        if sp.pos.shape != (n, 3) or sp.vel.shape != (n, 3) or sp.acc.shape != (n, 3):
            sp.validate(n)
        self.params.pack(self.n, self._P)
        rover_step_kernel(float(dt), self._P, self._state, self._poi_acc, self._armed,
                          self.battery_remaining, self._effort, sp.pos, sp.vel, sp.acc)
