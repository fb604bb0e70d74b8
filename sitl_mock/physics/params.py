"""Physical and controller parameters of the mock vehicles.

Every field is a plain attribute holding a float **or** an ``(n,)`` array (one value per
vehicle). The banks read every field again at each ``step``, so the autopilot's PARAM
protocol can change a limit at run time simply by assigning to it (``params.xy_vel_max = 5``
or ``params.xy_vel_max[i] = 5`` after turning it into an array with
:meth:`QuadParams.per_vehicle`).

Units are SI; angles in radians; frames: NED (north, east, down) for the world, FRD
(forward, right, down) for the body. The PX4 parameter each field mirrors is given in
brackets; the default values are PX4's (mc_pos_control / SIH 10040_sihsim_quadx) unless the
docstring says "fitted", in which case the value comes from ``benchmarks/fit_mock_response.py``
(fitted against the PX4 SIH reference flights ``tests/data/px4_sih``, see ``docs/mock_fidelity.md``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["QuadParams", "RoverParams", "ParamError"]


class ParamError(ValueError):
    """A parameter has an invalid value (names the field)."""


def _deg(x: float) -> float:
    return math.radians(x)


class _ParamsBase:
    """Shared helpers: packing into a ``(n_fields, n)`` array for the compiled kernels."""

    _kernel_fields: tuple[str, ...] = ()

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))  # type: ignore[arg-type]

    def per_vehicle(self, n: int):
        """Return a copy whose every field is a writable ``(n,)`` float64 array."""
        out = dataclasses.replace(self)  # type: ignore[type-var]
        for name in self.field_names():
            val = np.asarray(getattr(self, name), dtype=np.float64)
            setattr(out, name, np.array(np.broadcast_to(val, (n,)), dtype=np.float64))
        return out

    def pack(self, n: int, out: np.ndarray | None = None) -> np.ndarray:
        """Pack the kernel fields into ``out`` of shape ``(len(_kernel_fields), n)``.

        Raises :class:`ParamError` naming the field when a value is not finite or has a
        shape that does not broadcast to ``(n,)``.
        """
        names = self._kernel_fields
        if out is None or out.shape != (len(names), n):
            out = np.empty((len(names), n), dtype=np.float64)
        vals = [getattr(self, name) for name in names]
        if all(type(v) is float or type(v) is int for v in vals):
            # fast path (all scalars): one broadcast assignment
            out[:] = np.array(vals, dtype=np.float64)[:, None]
        else:
            for k, name in enumerate(names):
                try:
                    out[k, :] = vals[k]
                except (ValueError, TypeError) as exc:
                    raise ParamError(
                        f"{type(self).__name__}.{name}: expected a number or ({n},) array, "
                        f"got {vals[k]!r}") from exc
        if not np.isfinite(out).all():
            bad = [names[k] for k in range(len(names)) if not np.all(np.isfinite(out[k]))]
            raise ParamError(f"{type(self).__name__}.{bad[0]}: value must be finite")
        return out


@dataclass
class QuadParams(_ParamsBase):
    """Quadrotor rigid body (thesis 2.18) + PX4 multicopter cascade parameters.

    Rigid body and actuators (SIH model 10040_sihsim_quadx unless marked fitted):

    - ``mass_kg`` [SIH_MASS] mass m (kg).
    - ``ixx, iyy, izz`` [SIH_IXX/IYY/IZZ] principal inertia J (kg m^2), body FRD axes.
    - ``thrust_max_n`` [4 x SIH_T_MAX] total thrust at normalised thrust 1 (N).
      Hover thrust (normalised) is ``mass_kg * g / thrust_max_n`` = 0.49 by default.
    - ``torque_max_xy_nm``, ``torque_max_z_nm`` torque limits |tau| per body axis (N m).
    - ``motor_tau_s`` [SIH_T_TAU] first-order lag of the thrust and torques (s); SIH default, confirmed by the fit (0.049).
    - ``drag_lin`` [SIH_KDV] linear drag force per airspeed, F = -drag_lin (v - wind)
      (N/(m/s)); SIH's 1.0, which the fit to the PX4 SIH velocity steps confirms (0.997).
    - ``drag_ang`` [SIH_KDW] angular drag torque per body rate (N m/(rad/s)).

    Attitude loop (thesis 2.23) generalised to SO(3) with a quaternion error:
    ``alpha_d = kappa1 * e_att - kappa2 * (omega - omega_d)``, with
    ``kappa1 = kappa2**2 / 4`` (critically damped error dynamics 2.24).

    - ``att_kappa2`` damping gain kappa2 (1/s); fitted to the mean velocity of PX4 SIH's
      ``vel_step`` and ``vel_step_ff`` flights (``benchmarks/fit_mock_response.py``; the inner-loop
      response time is in docs/mock_fidelity.md).
    - ``rate_max_xy`` [MC_ROLLRATE_MAX, MC_PITCHRATE_MAX] body roll/pitch rate limit (rad/s).
    - ``rate_max_z`` [MC_YAWRATE_MAX] yaw rate limit (rad/s).
    - ``yaw_weight`` [MC_YAW_P / MC_ROLL_P = 2.8 / 6.5] share of the yaw error used next to the
      tilt error (PX4's reduced-attitude priority: tilt first).

    Position / velocity controller (PX4 mc_pos_control ``PositionControl``):

    - ``xy_p`` [MPC_XY_P] horizontal position gain (1/s); ``z_p`` [MPC_Z_P].
    - ``xy_vel_p``, ``xy_vel_i``, ``xy_vel_d`` [MPC_XY_VEL_P_ACC, _I_ACC, _D_ACC]
      horizontal velocity PID (1/s, 1/s^2, 1); PX4 defaults 1.8, 0.4, 0.2.
    - ``z_vel_p``, ``z_vel_i``, ``z_vel_d`` [MPC_Z_VEL_P_ACC, _I_ACC, _D_ACC]; PX4 defaults
      4, 2, 0.
    - ``xy_vel_max`` [MPC_XY_VEL_MAX] horizontal speed limit (m/s).
    - ``z_vel_max_up`` [MPC_Z_VEL_MAX_UP], ``z_vel_max_dn`` [MPC_Z_VEL_MAX_DN] (m/s).
    - ``acc_hor_max`` [MPC_ACC_HOR_MAX] limit on the horizontal acceleration *setpoint*
      (m/s^2), i.e. acceleration feed-forward / acceleration-only offboard setpoints. The
      velocity loop's output is limited by the tilt and thrust limits only, as in PX4
      offboard (PX4 applies MPC_ACC_HOR_MAX in its trajectory smoothing, not in
      PositionControl).
    - ``tilt_max_rad`` [MPC_TILTMAX_AIR] tilt limit of the thrust vector (rad).
    - ``thr_min``, ``thr_max`` [MPC_THR_MIN, MPC_THR_MAX] normalised collective thrust
      limits in flight; ``thr_xy_marg`` [MPC_THR_XY_MARG] horizontal thrust margin.
    - ``vel_d_lp_hz`` cut-off of the velocity-derivative low-pass used by the D term (Hz).

    Battery (simple model): state of charge drains at ``(thrust/hover)^1.5 / endurance``
    per second while armed, so ``battery_endurance_s`` is the hover endurance (s).
    """

    mass_kg: float = 1.0
    ixx: float = 0.025
    iyy: float = 0.025
    izz: float = 0.030
    thrust_max_n: float = 20.0
    torque_max_xy_nm: float = 2.0
    torque_max_z_nm: float = 0.2
    motor_tau_s: float = 0.05
    drag_lin: float = 1.0
    drag_ang: float = 0.025
    att_kappa2: float = 17.33
    rate_max_xy: float = _deg(220.0)
    rate_max_z: float = _deg(200.0)
    xy_p: float = 0.95
    z_p: float = 1.0
    xy_vel_p: float = 1.8
    xy_vel_i: float = 0.4
    xy_vel_d: float = 0.2
    z_vel_p: float = 4.0
    z_vel_i: float = 2.0
    z_vel_d: float = 0.0
    xy_vel_max: float = 12.0
    z_vel_max_up: float = 3.0
    z_vel_max_dn: float = 1.5
    acc_hor_max: float = 3.0
    tilt_max_rad: float = _deg(45.0)
    thr_min: float = 0.12
    thr_max: float = 1.0
    thr_xy_marg: float = 0.3
    vel_d_lp_hz: float = 5.0
    battery_endurance_s: float = 1200.0
    yaw_weight: float = 0.43

    _kernel_fields = (
        "mass_kg", "ixx", "iyy", "izz", "thrust_max_n", "torque_max_xy_nm", "torque_max_z_nm",
        "motor_tau_s", "drag_lin", "drag_ang", "att_kappa2", "rate_max_xy", "rate_max_z",
        "xy_p", "z_p", "xy_vel_p", "xy_vel_i", "xy_vel_d", "z_vel_p", "z_vel_i", "z_vel_d",
        "xy_vel_max", "z_vel_max_up", "z_vel_max_dn", "acc_hor_max", "tilt_max_rad",
        "thr_min", "thr_max", "thr_xy_marg", "vel_d_lp_hz", "battery_endurance_s", "yaw_weight",
    )

    def hover_thrust(self) -> np.ndarray | float:
        """Normalised collective thrust that balances gravity: m g / thrust_max_n."""
        return np.asarray(self.mass_kg) * 9.80665 / np.asarray(self.thrust_max_n)


@dataclass
class RoverParams(_ParamsBase):
    """Differential-drive rover (thesis 2.10) with point-of-interest control (2.13)-(2.17).

    - ``mass_kg`` m (kg), ``inertia`` J about the vertical axis (kg m^2).
    - ``poi_distance_m`` d: distance of the point of interest ahead of the wheel-axis centre
      (m, must be non-zero: the POI kinematics are holonomic only for d != 0).
    - ``force_max_n`` |F| limit (N), ``torque_max_nm`` |tau| limit (N m).
    - ``speed_max`` limit on the commanded POI speed (m/s), ``acc_max`` on the commanded POI
      acceleration (m/s^2).
    - ``pos_p`` position gain (1/s) and ``vel_p`` velocity gain (1/s) of the POI loop
      (u = vel_p (v_sp - v) + a_ff, v_sp = pos_p (p_sp - p) + v_ff).
    - ``wheel_damping`` brake gain while disarmed (1/s).
    - ``battery_endurance_s`` endurance at full force (s).
    """

    mass_kg: float = 5.0
    inertia: float = 0.2
    poi_distance_m: float = 0.2
    force_max_n: float = 20.0
    torque_max_nm: float = 2.0
    speed_max: float = 2.0
    acc_max: float = 2.0
    pos_p: float = 1.0
    vel_p: float = 3.0
    wheel_damping: float = 5.0
    battery_endurance_s: float = 3600.0

    _kernel_fields = (
        "mass_kg", "inertia", "poi_distance_m", "force_max_n", "torque_max_nm", "speed_max",
        "acc_max", "pos_p", "vel_p", "wheel_damping", "battery_endurance_s",
    )
