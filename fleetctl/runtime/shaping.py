"""Setpoint shaping: the law's accelerations -> what each vehicle's offboard controller gets.

The law gives u_i [N]; the outer loop passes a_i = u_i/m_i [m/s²] (mission frame, (n, dim))
with the measured state, and a shaper returns :class:`Setpoints` (mission ENU, (n, 3)):

- :class:`VelocityShaper` (``flight.setpoint_mode: velocity``, the default): the commanded
  velocity integrates the law, v_cmd ← v_cmd + a_i·Δt, and is kept within
  ``velocity_leash`` of the measured velocity (the vehicle cannot lag it by more); sent with
  the acceleration feed-forward a_i + k·v_cmd, where k·v_cmd cancels the vehicle's linear drag
  (``flight.drag_coefficient`` k; PX4 SIH: 1 s⁻¹). Without it PX4's velocity PID only works the
  drag off with its integrator: a 1 m/s step reaches 90 % after 4-10 s instead of 0.8-0.9 s
  (docs/px4_reference.md), so v_cmd = ∫a_i would be flown late. v_cmd starts at the mission's
  initial velocities. With ``flight.error_compensation`` the horizontal velocity setpoint is
  v_cmd + (v̂ − ṽ): PX4 closes its velocity loop on its own estimate v̂, whose error e_v
  (0.14 m/s RMS tuned, 0.3 default on SIH) the vehicle flies as a real velocity error and
  integrates into drift; shifting the setpoint by the state filter's estimate of e_v (v̂ − ṽ,
  ṽ the filter's true velocity) makes PX4's loop act on v_cmd − ṽ instead, so the true velocity
  follows v_cmd. On the PX4 SIH recordings the 30 s integral of the filter's velocity error is
  0.21 m median against 0.69 m for the telemetry's (tuned EKF2; 0.57 against 2.13 m default).
- :class:`AccelerationShaper` (``acceleration``): a_i + k·v (the same drag compensation, on the
  measured velocity) as the (gravity-compensated) acceleration setpoint; PX4 closes no
  velocity or altitude loop then.
- 2-D missions hold each vehicle's altitude ``z_ref`` (:func:`altitude_hold_velocity`, a P
  loop, in velocity mode; :func:`altitude_hold_acceleration`, a PD loop, in acceleration
  mode); in velocity mode the vertical feed-forward stays unset (NaN).

Every shaper also returns the acceleration it expects the vehicle to make (``expected``: the
law's a_i horizontally, the altitude loop's vertically), the input of the state filter.
All gains are named in :class:`ShapingParams`; another shaper has the same ``shape``
contract (built in :func:`make_shaper`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetctl.link import frames


@dataclass(frozen=True)
class ShapingParams:
    """Attributes:
        mode: ``"velocity"`` or ``"acceleration"``.
        velocity_leash: |v_cmd − v| bound in velocity mode [m/s] (``flight.velocity_leash``).
        alt_kp: altitude P gain in velocity mode [1/s]; alt_vz_max: its bound [m/s].
        alt_acc_kp: altitude PD proportional gain in acceleration mode [1/s²];
        alt_acc_kd: its damping gain [1/s]; alt_az_max: its bound [m/s²].
    """

    mode: str = "velocity"
    velocity_leash: float = 1.0
    drag_coefficient: float = 1.0
    error_compensation: bool = True
    max_compensation: float = 0.6
    vel_tau: float = 0.4
    alt_tau: float = 0.3
    alt_kp: float = 1.2
    alt_vz_max: float = 1.5
    alt_acc_kp: float = 2.0
    alt_acc_kd: float = 2.0
    alt_az_max: float = 3.0

    @classmethod
    def from_flight(cls, flight) -> "ShapingParams":
        """From a mission's ``flight:`` section (mode, leash, drag; the altitude gains are fixed)."""
        return cls(mode=flight.setpoint_mode, velocity_leash=float(flight.velocity_leash),
                   drag_coefficient=float(flight.drag_coefficient), error_compensation=bool(flight.error_compensation))


@dataclass(frozen=True, eq=False)
class Setpoints:
    """One tick's setpoints for the active agents (n of them).

    Attributes:
        vel3: (n, 3) velocity setpoints [m/s; ENU] or None (acceleration mode).
        acc3: (n, 3) acceleration setpoints / feed-forward [m/s²; ENU]; NaN = unset.
        recorded: (n, dim) the setpoint the mission record logs (v_cmd, or a_i).
        expected: (n, 3) the acceleration the vehicle is expected to make [m/s²; ENU] (the
            state filter's input).
    """

    vel3: np.ndarray | None
    acc3: np.ndarray
    recorded: np.ndarray
    expected: np.ndarray | None = None


def leashed(v_cmd: np.ndarray, v: np.ndarray, leash: float) -> np.ndarray:
    """``v_cmd`` (n, dim) moved toward the measured ``v`` until |v_cmd − v| ≤ ``leash`` [m/s]."""
    dv = v_cmd - v
    nrm = np.linalg.norm(dv, axis=1, keepdims=True)
    return v + dv * np.minimum(1.0, leash / np.maximum(nrm, 1e-9))


def altitude_hold_velocity(z_ref: np.ndarray, z: np.ndarray, kp: float, vz_max: float) -> np.ndarray:
    """Vertical velocity [m/s; up] of a P loop on altitude: clip(kp·(z_ref − z), ±vz_max)."""
    return np.clip(kp * (z_ref - z), -vz_max, vz_max)


def altitude_hold_acceleration(z_ref: np.ndarray, z: np.ndarray, vz: np.ndarray, kp: float, kd: float,
                               az_max: float) -> np.ndarray:
    """Vertical acceleration [m/s²; up] of a PD loop on altitude: clip(kp·(z_ref − z) − kd·vz, ±az_max)."""
    return np.clip(kp * (z_ref - z) - kd * vz, -az_max, az_max)


class VelocityShaper:
    """Velocity setpoints with acceleration feed-forward (see the module docstring).

    Args:
        params: :class:`ShapingParams`. dim: mission dimension.
        z_ref: (N,) altitude held by 2-D missions [m]. v_cmd0: (N, dim) initial v_cmd [m/s].
    State: ``v_cmd`` (N, dim), rows of lost agents frozen.
    """

    def __init__(self, params: ShapingParams, dim: int, z_ref: np.ndarray, v_cmd0: np.ndarray):
        self.p = params
        self.dim = dim
        self.z_ref = z_ref
        self.v_cmd = v_cmd0.copy()

    def shape(self, idx: np.ndarray, acc: np.ndarray, v: np.ndarray, p3: np.ndarray, v3: np.ndarray,
              dt: float, v3_telemetry: np.ndarray | None = None) -> Setpoints:
        """``idx`` (n,) active agents; ``acc`` (n, dim) a_i [m/s²]; ``v`` (n, dim) their
        measured (filtered) velocities; ``p3``, ``v3`` (N, 3) the whole fleet [ENU]; ``dt`` [s];
        ``v3_telemetry`` (N, 3) the autopilot's own velocity estimates when ``v3`` comes from a
        state filter (None: no error compensation)."""
        p = self.p
        vc = leashed(self.v_cmd[idx] + acc * dt, v, p.velocity_leash)
        self.v_cmd[idx] = vc
        vel3 = frames.lift(vc, self.dim, 0.0)
        if p.error_compensation and v3_telemetry is not None:
            h = min(self.dim, 2)
            corr = v3_telemetry[idx, :h] - v3[idx, :h]
            nrm = np.linalg.norm(corr, axis=1, keepdims=True)
            corr = corr * np.minimum(1.0, p.max_compensation / np.maximum(nrm, 1e-9))
            vel3[:, :h] += np.nan_to_num(corr)
        acc3 = frames.lift(acc + p.drag_coefficient * vc, self.dim, np.nan)
        expected = frames.lift(acc + (vc - v) / p.vel_tau, self.dim, 0.0)
        if self.dim < 3:
            vz = altitude_hold_velocity(self.z_ref[idx], p3[idx, 2], p.alt_kp, p.alt_vz_max)
            vel3[:, 2] = vz
            expected[:, 2] = (vz - v3[idx, 2]) / p.alt_tau
        return Setpoints(vel3, acc3, self.v_cmd[idx], expected)


class AccelerationShaper:
    """Acceleration setpoints (see the module docstring); same ``shape`` contract as
    :class:`VelocityShaper`, no state."""

    def __init__(self, params: ShapingParams, dim: int, z_ref: np.ndarray):
        self.p = params
        self.dim = dim
        self.z_ref = z_ref

    def shape(self, idx, acc, v, p3, v3, dt, v3_telemetry=None) -> Setpoints:
        p = self.p
        acc3 = frames.lift(acc + p.drag_coefficient * v if p.drag_coefficient else acc, self.dim, 0.0)
        expected = frames.lift(acc, self.dim, 0.0)
        if self.dim < 3:
            az = altitude_hold_acceleration(self.z_ref[idx], p3[idx, 2], v3[idx, 2], p.alt_acc_kp,
                                            p.alt_acc_kd, p.alt_az_max)
            acc3[:, 2] = az
            expected[:, 2] = az
        return Setpoints(None, acc3, acc, expected)


def make_shaper(params: ShapingParams, dim: int, z_ref: np.ndarray, v_start: np.ndarray):
    """The shaper of ``params.mode``; ``v_start`` (N, dim) is v_cmd's start in velocity mode."""
    if params.mode == "velocity":
        return VelocityShaper(params, dim, z_ref, v_start)
    return AccelerationShaper(params, dim, z_ref)
