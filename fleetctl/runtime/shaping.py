"""Setpoint shaping: the law's accelerations -> what each vehicle's offboard controller gets.

The law gives u_i [N]; the outer loop passes a_i = u_i/m_i [m/s²] (mission frame, (n, dim))
with the measured state, and a shaper returns :class:`Setpoints` (mission ENU, (n, 3)):

- :class:`VelocityShaper` (``flight.setpoint_mode: velocity``, the default): the commanded
  velocity integrates the law, v_cmd ← v_cmd + a_i·Δt, and is kept within
  ``velocity_leash`` of the measured velocity (the vehicle cannot lag it by more); sent with
  a_i as acceleration feed-forward. v_cmd starts at the mission's initial velocities.
- :class:`AccelerationShaper` (``acceleration``): a_i as the (gravity-compensated)
  acceleration setpoint.
- 2-D missions hold each vehicle's altitude ``z_ref`` (:func:`altitude_hold_velocity`, a P
  loop, in velocity mode; :func:`altitude_hold_acceleration`, a PD loop, in acceleration
  mode); in velocity mode the vertical feed-forward stays unset (NaN).

All gains are named in :class:`ShapingParams`. Where the next steps plug in: a
drag-compensating feed-forward, or an outer correction of the acceleration tracking error on
real PX4, is another shaper with the same ``shape`` contract (built in :func:`make_shaper`).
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
    alt_kp: float = 1.2
    alt_vz_max: float = 1.5
    alt_acc_kp: float = 2.0
    alt_acc_kd: float = 2.0
    alt_az_max: float = 3.0

    @classmethod
    def from_flight(cls, flight) -> "ShapingParams":
        """From a mission's ``flight:`` section (mode and leash; the altitude gains are fixed)."""
        return cls(mode=flight.setpoint_mode, velocity_leash=float(flight.velocity_leash))


@dataclass(frozen=True, eq=False)
class Setpoints:
    """One tick's setpoints for the active agents (n of them).

    Attributes:
        vel3: (n, 3) velocity setpoints [m/s; ENU] or None (acceleration mode).
        acc3: (n, 3) acceleration setpoints / feed-forward [m/s²; ENU]; NaN = unset.
        recorded: (n, dim) the setpoint the mission record logs (v_cmd, or a_i).
    """

    vel3: np.ndarray | None
    acc3: np.ndarray
    recorded: np.ndarray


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
              dt: float) -> Setpoints:
        """``idx`` (n,) active agents; ``acc`` (n, dim) a_i [m/s²]; ``v`` (n, dim) their
        measured velocities; ``p3``, ``v3`` (N, 3) the whole fleet [ENU]; ``dt`` [s]."""
        vc = leashed(self.v_cmd[idx] + acc * dt, v, self.p.velocity_leash)
        self.v_cmd[idx] = vc
        vel3 = frames.lift(vc, self.dim, 0.0)
        acc3 = frames.lift(acc, self.dim, np.nan)
        if self.dim < 3:
            vel3[:, 2] = altitude_hold_velocity(self.z_ref[idx], p3[idx, 2], self.p.alt_kp, self.p.alt_vz_max)
        return Setpoints(vel3, acc3, self.v_cmd[idx])


class AccelerationShaper:
    """Acceleration setpoints (see the module docstring); same ``shape`` contract as
    :class:`VelocityShaper`, no state."""

    def __init__(self, params: ShapingParams, dim: int, z_ref: np.ndarray):
        self.p = params
        self.dim = dim
        self.z_ref = z_ref

    def shape(self, idx, acc, v, p3, v3, dt) -> Setpoints:
        acc3 = frames.lift(acc, self.dim, 0.0)
        if self.dim < 3:
            p = self.p
            acc3[:, 2] = altitude_hold_acceleration(self.z_ref[idx], p3[idx, 2], v3[idx, 2], p.alt_acc_kp,
                                                    p.alt_acc_kd, p.alt_az_max)
        return Setpoints(None, acc3, acc)


def make_shaper(params: ShapingParams, dim: int, z_ref: np.ndarray, v_start: np.ndarray):
    """The shaper of ``params.mode``; ``v_start`` (N, dim) is v_cmd's start in velocity mode."""
    if params.mode == "velocity":
        return VelocityShaper(params, dim, z_ref, v_start)
    return AccelerationShaper(params, dim, z_ref)
