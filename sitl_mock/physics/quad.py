"""Quadrotor bank: rigid body (thesis 2.18) + PX4's position/velocity cascade + attitude loop.

Per vehicle and per physics step ``dt`` (250 Hz by default), in this order:

1. **Position loop** (PX4 ``PositionControl::_positionControl``): ``v_sp = K_p (p_sp - p) + v_ff``
   per axis where set, horizontal speed limited to ``xy_vel_max`` giving priority to the
   position term (``ControlMath::constrainXY``), vertical to ``[-z_vel_max_up, z_vel_max_dn]``.
2. **Velocity PID** (``_velocityControl``): ``a_sp = K_v e_v + int - K_d v_dot + a_ff`` with
   PX4's vertical integrator clamp (+-g), vertical anti-windup at the thrust limits, vertical
   thrust priority with a horizontal margin, and tracking anti-windup horizontally. The
   horizontal acceleration *setpoint* (feed-forward / acceleration-only offboard) is limited to
   ``acc_hor_max``; as on PX4 in offboard, the velocity loop's own output is limited only by
   the tilt and thrust limits (the PX4 recordings confirm it, see docs/mock_fidelity.md).
3. **Acceleration -> thrust and attitude** (``_accelerationControl``): thesis (2.26), (2.29),
   (2.31) generalised to 3-D with yaw: desired body z axis
   ``z_b = (-a_x, -a_y, g)/|.|`` (horizontal and vertical decoupled as PX4's MPC_ACC_DECOUPLE),
   tilted at most ``tilt_max_rad``; collective thrust ``T = h (1 - a_z/g) / cos(tilt)`` with h
   the hover thrust (2.26); yaw from the yaw setpoint (PX4 ``bodyzToAttitude``).
4. **Attitude loop** (thesis 2.23 on SO(3)): the error quaternion is PX4's (tilt first: the
   reduced attitude that only turns the thrust axis, then ``yaw_weight`` of the remaining yaw,
   MC_YAW_P/MC_ROLL_P), ``rate_sp = (kappa1/kappa2) e_q + omega_ff``
   limited per axis to the rate limits, ``alpha = kappa2 (rate_sp - omega)``, i.e.
   ``alpha = kappa1 e - kappa2 (omega - omega_ff)`` while unsaturated, with
   ``kappa1 = kappa2^2/4`` (critically damped (2.24)); torques ``tau = J alpha + omega x J omega``
   (the linearising input 2.19), clamped to the torque limits.
5. **Actuators**: first-order lag ``motor_tau_s`` on thrust and torques; thrust in
   [0, thrust_max_n].
6. **Rigid body** (2.18) in NED/FRD: ``m dv/dt = R (0, 0, -F) + m g e3 - drag_lin (v - wind)``,
   ``J domega/dt = tau - omega x J omega - drag_ang omega``, quaternion kinematics; semi-implicit
   Euler.
7. **Ground contact**: the ground is the spawn's down coordinate; a vehicle pushed into it
   stops there, levels (keeps its yaw) and sits still (``landed``); disarmed vehicles have
   their motors off (they fall if disarmed in the air) and their integrators reset.

Response time of the inner loop (an acceleration step to 90 % of the command) and the hover
thrust are measured by ``tests/test_mock_physics.py`` and documented in ``docs/mock_fidelity.md``.

Why this module is longer than the project's ~400-line guide: :func:`quad_step_kernel` is one
numba kernel (about 300 lines) that steps every vehicle's whole cascade in one compiled loop, in
the order listed above; splitting it into several compiled functions would split that order
across files without making any part testable alone (the tests drive :class:`QuadBank`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._math import _JIT, G, clamp, qmul, quat_between, quat_to_rot, quat_yaw, rot_to_quat, wrap_pi
from .estimator import EstimatorBank
from .params import QuadParams
from .setpoints import Setpoints

__all__ = ["QuadBank", "G", "PHYSICS_HZ"]

PHYSICS_HZ = 250.0  # default physics rate (Hz): call bank.step(1 / PHYSICS_HZ, sp)

# Row indices into the packed parameter array; must follow QuadParams._kernel_fields.
(MASS, IXX, IYY, IZZ, TMAX, TQXY, TQZ, MTAU, KDV, KDW, KAP2, RMXY, RMZ,
 XYP, ZP, XYVP, XYVI, XYVD, ZVP, ZVI, ZVD, XYVMAX, ZVUP, ZVDN, ACCH, TILT,
 THRMIN, THRMAX, THRMARG, VDLP, BATEND, YAWW) = range(32)
assert len(QuadParams._kernel_fields) == 32


@njit(**_JIT)
def _constrain_xy(v0x, v0y, v1x, v1y, vmax):
    """PX4 ControlMath::constrainXY: v0 + v1 limited to vmax, priority to v0."""
    sx = v0x + v1x
    sy = v0y + v1y
    if math.hypot(sx, sy) <= vmax:
        return sx, sy
    n0 = math.hypot(v0x, v0y)
    n1 = math.hypot(v1x, v1y)
    if n0 >= vmax:
        return v0x / n0 * vmax, v0y / n0 * vmax
    if n1 < 1e-3:
        if n0 < 1e-9:
            return 0.0, 0.0
        return v0x / n0 * vmax, v0y / n0 * vmax
    if n0 < 1e-3:
        return v1x / n1 * vmax, v1y / n1 * vmax
    ux = v1x / n1
    uy = v1y / n1
    m = ux * v0x + uy * v0y
    c = v0x * v0x + v0y * v0y - vmax * vmax
    s = -m + math.sqrt(max(m * m - c, 0.0))
    return v0x + ux * s, v0y + uy * s


@njit(**_JIT)
def quad_step_kernel(dt, P, pos, vel, acc, quat, omega, act, vel_int, veld, yaw_hold,
                     battery, landed, armed, ground, thr_sp_out,
                     sp_pos, sp_vel, sp_acc, sp_yaw, sp_yaw_rate, wind, epos, evel, eatt, ehov):
    """Advance every vehicle of the bank by ``dt`` seconds, in place.

    Shapes: P (32, n); pos, vel, acc, omega, vel_int, veld, wind, sp_pos, sp_vel, sp_acc (n, 3);
    quat (n, 4) wxyz body FRD -> NED; act (n, 4) = actual [thrust N, tau_x, tau_y, tau_z N m];
    yaw_hold, battery, ground, thr_sp_out, sp_yaw, sp_yaw_rate (n,); landed, armed (n,) bool;
    epos, evel (n, 3): estimate error (estimate - truth): the position and velocity loops act on
    the estimate ``pos + epos``, ``vel + evel``, as PX4's do on EKF2's; the physics on the truth.
    eatt (n, 3): attitude estimate error (small body-axis angles, rad): the attitude loop drives
    the *estimated* attitude ``q (x) dq(eatt)`` to its setpoint, so the true thrust axis is off
    by the error. ehov (n,): relative error of the hover-thrust belief (thrust for a_z = 0 is
    ``hover (1 + ehov)``; the vertical integrator absorbs it in velocity control, acceleration-
    only setpoints show it, as PX4's hover-thrust estimate does).
    """
    n = pos.shape[0]
    R = np.empty((3, 3))
    Rsp = np.empty((3, 3))
    vsp = np.empty(3)
    vpos = np.empty(3)
    verr = np.empty(3)
    asp = np.empty(3)
    for i in range(n):
        m = P[MASS, i]
        Jx = P[IXX, i]
        Jy = P[IYY, i]
        Jz = P[IZZ, i]
        tmax = P[TMAX, i]
        hover = m * G / tmax
        qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        quat_to_rot(qw, qx, qy, qz, R)
        # the estimated attitude (what the attitude loop and the heading act on)
        hx, hy, hz = 0.5 * eatt[i, 0], 0.5 * eatt[i, 1], 0.5 * eatt[i, 2]
        pw, px_, py_, pz_ = qmul(qw, qx, qy, qz, 1.0, hx, hy, hz)
        pn = math.sqrt(pw * pw + px_ * px_ + py_ * py_ + pz_ * pz_)
        pw, px_, py_, pz_ = pw / pn, px_ / pn, py_ / pn, pz_ / pn
        ezx = 2.0 * (px_ * pz_ + pw * py_)
        ezy = 2.0 * (py_ * pz_ - pw * px_)
        ezz = 1.0 - 2.0 * (px_ * px_ + py_ * py_)
        yaw_now = quat_yaw(pw, px_, py_, pz_)
        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]

        f_cmd = 0.0
        tq_x = 0.0
        tq_y = 0.0
        tq_z = 0.0
        thr_norm_sp = 0.0
        if armed[i]:
            # ---------------- yaw setpoint ----------------
            if math.isnan(yaw_hold[i]):
                yaw_hold[i] = yaw_now
            yaw_rate_ff = 0.0
            if math.isfinite(sp_yaw[i]):
                yaw_hold[i] = wrap_pi(sp_yaw[i])
            elif math.isfinite(sp_yaw_rate[i]):
                yaw_rate_ff = clamp(sp_yaw_rate[i], -P[RMZ, i], P[RMZ, i])
                yaw_hold[i] = wrap_pi(yaw_hold[i] + yaw_rate_ff * dt)
            if landed[i]:
                yaw_hold[i] = yaw_now
            # PX4's take-off gate (FlightTask::_checkTakeoff, TakeoffHandling): on the ground the
            # thrust stays idle until a setpoint asks to climb (position 0.2 m above the estimate
            # or an upward velocity above 0.3 m/s), so an estimate that drifts under a Hold
            # setpoint does not lift an armed vehicle off
            grounded = False
            if landed[i]:
                want = False
                if math.isfinite(sp_pos[i, 2]) and sp_pos[i, 2] < pos[i, 2] + epos[i, 2] - 0.2:
                    want = True
                if math.isfinite(sp_vel[i, 2]) and sp_vel[i, 2] < -0.3:
                    want = True
                if math.isfinite(sp_acc[i, 2]) and sp_acc[i, 2] < -0.5 and math.isnan(sp_pos[i, 2]) \
                        and math.isnan(sp_vel[i, 2]):
                    want = True
                grounded = not want
            # ---------------- position loop ----------------
            for k in range(3):
                vpos[k] = 0.0
                gain = P[XYP, i] if k < 2 else P[ZP, i]
                vsp[k] = sp_vel[i, k]
                e = sp_pos[i, k] - (pos[i, k] + epos[i, k])
                if math.isfinite(e):
                    vpos[k] = e * gain
                    if math.isnan(vsp[k]):
                        vsp[k] = vpos[k]
                    else:
                        vsp[k] += vpos[k]
            if math.isfinite(vsp[0]) and math.isfinite(vsp[1]):
                vsp[0], vsp[1] = _constrain_xy(vpos[0], vpos[1], vsp[0] - vpos[0],
                                               vsp[1] - vpos[1], P[XYVMAX, i])
            else:
                for k in range(2):
                    if math.isfinite(vsp[k]):
                        vsp[k] = clamp(vsp[k], -P[XYVMAX, i], P[XYVMAX, i])
            if math.isfinite(vsp[2]):
                vsp[2] = clamp(vsp[2], -P[ZVUP, i], P[ZVDN, i])
            # ---------------- velocity PID ----------------
            vel_int[i, 2] = clamp(vel_int[i, 2], -G, G)
            # acceleration setpoint (feed-forward), horizontal part limited to acc_hor_max
            afx = sp_acc[i, 0]
            afy = sp_acc[i, 1]
            afn = math.hypot(afx, afy)
            if afn > P[ACCH, i]:
                afx = afx / afn * P[ACCH, i]
                afy = afy / afn * P[ACCH, i]
            for k in range(3):
                kp = P[XYVP, i] if k < 2 else P[ZVP, i]
                kd = P[XYVD, i] if k < 2 else P[ZVD, i]
                verr[k] = vsp[k] - (vel[i, k] + evel[i, k])
                a_vel = verr[k] * kp + vel_int[i, k] - veld[i, k] * kd
                a_ff = afx if k == 0 else (afy if k == 1 else sp_acc[i, 2])
                if math.isfinite(a_vel):
                    asp[k] = a_vel + a_ff if math.isfinite(a_ff) else a_vel
                else:
                    asp[k] = a_ff if math.isfinite(a_ff) else 0.0
            alim_x = asp[0]
            alim_y = asp[1]
            # ---------------- acceleration -> thrust vector (2.26), (2.29), (2.31) ----------------
            bz0 = -alim_x
            bz1 = -alim_y
            bz2 = G
            nb = math.sqrt(bz0 * bz0 + bz1 * bz1 + bz2 * bz2)
            bz0 /= nb
            bz1 /= nb
            bz2 /= nb
            # limit tilt (ControlMath::limitTilt, world unit (0,0,1))
            ang = math.acos(clamp(bz2, -1.0, 1.0))
            tmx = P[TILT, i]
            if ang > tmx:
                rx = bz0
                ry = bz1
                rn = math.hypot(rx, ry)
                if rn < 1e-9:
                    rx, ry, rn = 1.0, 0.0, 1.0
                bz0 = math.sin(tmx) * rx / rn
                bz1 = math.sin(tmx) * ry / rn
                bz2 = math.cos(tmx)
            thr_ned_z = asp[2] * (hover / G) - hover * (1.0 + ehov[i])
            coll = min(thr_ned_z / bz2, -P[THRMIN, i])
            t0 = bz0 * coll
            t1 = bz1 * coll
            t2 = bz2 * coll
            # vertical anti-windup
            thrmax = P[THRMAX, i]
            if (t2 >= -P[THRMIN, i] and verr[2] >= 0.0) or (t2 <= -thrmax and verr[2] <= 0.0):
                verr[2] = 0.0
            # vertical priority with horizontal margin
            txy = math.hypot(t0, t1)
            alloc = min(txy, P[THRMARG, i])
            tz_max2 = thrmax * thrmax - alloc * alloc
            t2 = max(t2, -math.sqrt(max(tz_max2, 0.0)))
            txy_max2 = thrmax * thrmax - t2 * t2
            txy_max = math.sqrt(txy_max2) if txy_max2 > 0.0 else 0.0
            if txy > txy_max:
                t0 = t0 / txy * txy_max
                t1 = t1 / txy * txy_max
            # horizontal tracking anti-windup (the acceleration limit counts as saturation)
            apx = t0 * (G / hover)
            apy = t1 * (G / hover)
            if asp[0] * asp[0] + asp[1] * asp[1] > apx * apx + apy * apy:
                lx, ly = apx, apy
            else:
                lx, ly = asp[0], asp[1]
            arw = 2.0 / P[XYVP, i] if P[XYVP, i] > 0.0 else 0.0
            verr[0] -= arw * (asp[0] - lx)
            verr[1] -= arw * (asp[1] - ly)
            for k in range(3):
                if not math.isfinite(verr[k]):
                    verr[k] = 0.0
            if not landed[i]:
                vel_int[i, 0] += verr[0] * P[XYVI, i] * dt
                vel_int[i, 1] += verr[1] * P[XYVI, i] * dt
                vel_int[i, 2] += verr[2] * P[ZVI, i] * dt
            elif verr[2] < 0.0:
                vel_int[i, 2] += verr[2] * P[ZVI, i] * dt
            if grounded:  # idle thrust, level, integrators reset (PX4 while ready_for_takeoff)
                t0 = 0.0
                t1 = 0.0
                t2 = -P[THRMIN, i]
                vel_int[i, 0] = 0.0
                vel_int[i, 1] = 0.0
                vel_int[i, 2] = 0.0
            # ---------------- thrust vector -> attitude setpoint (bodyzToAttitude) ----------------
            tn = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            thr_norm_sp = tn
            if tn > 1e-9:
                zx, zy, zz = -t0 / tn, -t1 / tn, -t2 / tn
            else:
                zx, zy, zz = 0.0, 0.0, 1.0
            ysp = yaw_hold[i]
            ycx, ycy = -math.sin(ysp), math.cos(ysp)
            # body_x = y_C x body_z
            bx0 = ycy * zz
            bx1 = -ycx * zz
            bx2 = ycx * zy - ycy * zx
            if zz < 0.0:
                bx0, bx1, bx2 = -bx0, -bx1, -bx2
            bn = math.sqrt(bx0 * bx0 + bx1 * bx1 + bx2 * bx2)
            if bn < 1e-9:
                bx0, bx1, bx2, bn = 0.0, 0.0, 1.0, 1.0
            bx0 /= bn
            bx1 /= bn
            bx2 /= bn
            by0 = zy * bx2 - zz * bx1
            by1 = zz * bx0 - zx * bx2
            by2 = zx * bx1 - zy * bx0
            Rsp[0, 0], Rsp[1, 0], Rsp[2, 0] = bx0, bx1, bx2
            Rsp[0, 1], Rsp[1, 1], Rsp[2, 1] = by0, by1, by2
            Rsp[0, 2], Rsp[1, 2], Rsp[2, 2] = zx, zy, zz
            dw, dx, dy, dz = rot_to_quat(Rsp)
            # ---------------- attitude loop (2.23) on SO(3) ----------------
            # PX4 AttitudeControl: tilt first (reduced attitude), yaw weighted by yaw_weight,
            # so a large yaw error never disturbs the thrust direction.
            rw, rx_, ry_, rz_ = quat_between(ezx, ezy, ezz, zx, zy, zz)
            rw, rx_, ry_, rz_ = qmul(rw, rx_, ry_, rz_, pw, px_, py_, pz_)  # reduced desired attitude
            mw, mx, my, mz = qmul(rw, -rx_, -ry_, -rz_, dw, dx, dy, dz)  # remaining yaw about z_d
            if mw < 0.0:
                mw, mx, my, mz = -mw, -mx, -my, -mz
            yw = clamp(P[YAWW, i], 0.0, 1.0)
            half = yw * math.atan2(mz, mw)
            dw, dx, dy, dz = qmul(rw, rx_, ry_, rz_, math.cos(half), 0.0, 0.0, math.sin(half))
            # q_err = conj(q) * q_d, expressed in body axes
            ew = pw * dw + px_ * dx + py_ * dy + pz_ * dz
            ex = pw * dx - px_ * dw - py_ * dz + pz_ * dy
            ey = pw * dy + px_ * dz - py_ * dw - pz_ * dx
            ez = pw * dz - px_ * dy + py_ * dx - pz_ * dw
            if ew < 0.0:
                ex, ey, ez = -ex, -ey, -ez
            k2 = P[KAP2, i]
            k1 = 0.25 * k2 * k2
            # yaw-rate feed-forward (world z) expressed in body axes: R^T (0, 0, r)
            ffx = R[2, 0] * yaw_rate_ff
            ffy = R[2, 1] * yaw_rate_ff
            ffz = R[2, 2] * yaw_rate_ff
            kp_att = k1 / k2 if k2 > 0.0 else 0.0
            rsx = clamp(kp_att * 2.0 * ex + ffx, -P[RMXY, i], P[RMXY, i])
            rsy = clamp(kp_att * 2.0 * ey + ffy, -P[RMXY, i], P[RMXY, i])
            rsz = clamp(kp_att * 2.0 * ez + ffz, -P[RMZ, i], P[RMZ, i])
            ax_ = k2 * (rsx - wx)
            ay_ = k2 * (rsy - wy)
            az_ = k2 * (rsz - wz)
            # tau = J alpha + omega x J omega (2.19)
            tq_x = Jx * ax_ + (wy * Jz * wz - wz * Jy * wy)
            tq_y = Jy * ay_ + (wz * Jx * wx - wx * Jz * wz)
            tq_z = Jz * az_ + (wx * Jy * wy - wy * Jx * wx)
            tq_x = clamp(tq_x, -P[TQXY, i], P[TQXY, i])
            tq_y = clamp(tq_y, -P[TQXY, i], P[TQXY, i])
            tq_z = clamp(tq_z, -P[TQZ, i], P[TQZ, i])
            f_cmd = clamp(tn, 0.0, 1.0) * tmax
        else:
            vel_int[i, 0] = 0.0
            vel_int[i, 1] = 0.0
            vel_int[i, 2] = 0.0
            yaw_hold[i] = math.nan
        thr_sp_out[i] = thr_norm_sp

        # ---------------- actuators: first-order lag ----------------
        tau_m = P[MTAU, i]
        a_m = 1.0 - math.exp(-dt / tau_m) if tau_m > 0.0 else 1.0
        act[i, 0] += a_m * (f_cmd - act[i, 0])
        act[i, 1] += a_m * (tq_x - act[i, 1])
        act[i, 2] += a_m * (tq_y - act[i, 2])
        act[i, 3] += a_m * (tq_z - act[i, 3])
        F = act[i, 0]

        # ---------------- rigid body (2.18) ----------------
        kdv = P[KDV, i]
        ax = (-R[0, 2] * F - kdv * (vel[i, 0] - wind[i, 0])) / m
        ay = (-R[1, 2] * F - kdv * (vel[i, 1] - wind[i, 1])) / m
        az = (-R[2, 2] * F - kdv * (vel[i, 2] - wind[i, 2])) / m + G
        kdw = P[KDW, i]
        dwx = (act[i, 1] - (wy * Jz * wz - wz * Jy * wy) - kdw * wx) / Jx
        dwy = (act[i, 2] - (wz * Jx * wx - wx * Jz * wz) - kdw * wy) / Jy
        dwz = (act[i, 3] - (wx * Jy * wy - wy * Jx * wx) - kdw * wz) / Jz
        wx += dwx * dt
        wy += dwy * dt
        wz += dwz * dt
        # quaternion kinematics q_dot = 0.5 q (x) (0, w)
        nqw = qw + 0.5 * dt * (-qx * wx - qy * wy - qz * wz)
        nqx = qx + 0.5 * dt * (qw * wx + qy * wz - qz * wy)
        nqy = qy + 0.5 * dt * (qw * wy - qx * wz + qz * wx)
        nqz = qz + 0.5 * dt * (qw * wz + qx * wy - qy * wx)
        qn = math.sqrt(nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz)
        nqw /= qn
        nqx /= qn
        nqy /= qn
        nqz /= qn
        v0 = vel[i, 0] + ax * dt
        v1 = vel[i, 1] + ay * dt
        v2 = vel[i, 2] + az * dt
        p0 = pos[i, 0] + v0 * dt
        p1 = pos[i, 1] + v1 * dt
        p2 = pos[i, 2] + v2 * dt

        # ---------------- ground contact ----------------
        on_ground = False
        if p2 >= ground[i]:
            if v2 >= 0.0 or az >= 0.0:
                on_ground = True
        if on_ground:
            p0 = pos[i, 0]
            p1 = pos[i, 1]
            p2 = ground[i]
            ax = (0.0 - vel[i, 0]) / dt
            ay = (0.0 - vel[i, 1]) / dt
            az = (0.0 - vel[i, 2]) / dt
            v0 = 0.0
            v1 = 0.0
            v2 = 0.0
            wx = 0.0
            wy = 0.0
            wz = 0.0
            yaw_g = quat_yaw(nqw, nqx, nqy, nqz)
            nqw, nqx, nqy, nqz = math.cos(0.5 * yaw_g), 0.0, 0.0, math.sin(0.5 * yaw_g)
            act[i, 1] = 0.0
            act[i, 2] = 0.0
            act[i, 3] = 0.0
        landed[i] = on_ground

        # velocity-derivative estimate for the D term (first-order low-pass)
        fc = P[VDLP, i]
        a_lp = 1.0 - math.exp(-dt * 2.0 * math.pi * fc) if fc > 0.0 else 1.0
        veld[i, 0] += a_lp * (ax - veld[i, 0])
        veld[i, 1] += a_lp * (ay - veld[i, 1])
        veld[i, 2] += a_lp * (az - veld[i, 2])

        pos[i, 0], pos[i, 1], pos[i, 2] = p0, p1, p2
        vel[i, 0], vel[i, 1], vel[i, 2] = v0, v1, v2
        acc[i, 0], acc[i, 1], acc[i, 2] = ax, ay, az
        quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3] = nqw, nqx, nqy, nqz
        omega[i, 0], omega[i, 1], omega[i, 2] = wx, wy, wz

        # ---------------- battery ----------------
        if armed[i] and P[BATEND, i] > 0.0:
            rel = (F / tmax) / hover
            battery[i] = max(0.0, battery[i] - dt * rel * math.sqrt(rel) / P[BATEND, i])


def _as_n3(name: str, a, n: int) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (n, 3)).copy()
    if arr.shape != (n, 3):
        raise ValueError(f"{name}: expected shape ({n}, 3) or (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: values must be finite")
    return arr


class QuadBank:
    """n quadrotors stepped together (no I/O, no clock; deterministic).

    State, all (n, ...) float64 arrays in the spawn frame (NED, metres, the origin of
    ``spawn_ned``); read them, don't write them except ``armed``:

    - ``pos_ned`` (n, 3) m, ``vel_ned`` (n, 3) m/s, ``acc_ned`` (n, 3) m/s^2 (kinematic).
    - ``quat`` (n, 4) w, x, y, z rotating body FRD into NED; ``omega`` (n, 3) body rates rad/s;
      ``euler`` (n, 3) roll, pitch, yaw (rad, ZYX).
    - ``landed`` (n,) bool: in ground contact. ``thrust`` (n,) actual normalised thrust 0..1.
    - ``thrust_sp`` (n,) normalised thrust the cascade asked for.
    - ``battery_remaining`` (n,) state of charge 0..1.
    - ``armed`` (n,) bool, settable (assign an array or index into it).

    The ground of vehicle i is at down = ``spawn_ned[i, 2]``; vehicles start there, landed.
    ``params`` is read at every step (fields may be scalars or (n,) arrays; change them at
    run time for the PARAM protocol).

    ``estimator`` (a profile name of :mod:`~sitl_mock.physics.estimator` or an
    ``EstimatorProfile``; default ``"ideal"``): the cascade acts on the estimate
    ``est_pos_ned`` / ``est_vel_ned`` = truth + ``estimator.pos_err`` / ``vel_err`` (seeded per
    vehicle by ``seed`` and the vehicle's fleet index ``first + i``; ``estimator_shared`` and
    ``estimator_stagger_s``: a noise realisation shared by the fleet as PX4 SIH's instances share
    one, see :class:`~sitl_mock.physics.estimator.EstimatorBank`); ``pos_ned`` etc. stay the
    true state.
    """

    def __init__(self, n: int, params: QuadParams | None = None, spawn_ned=None, seed: int = 0,
                 yaw0=None, estimator="ideal", first: int = 0, estimator_shared: float = 0.0,
                 estimator_stagger_s: float = 3.3):
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"QuadBank.n: expected a non-negative integer, got {n!r}")
        self.n = int(n)
        self.params = params if params is not None else QuadParams()
        spawn = np.zeros((self.n, 3)) if spawn_ned is None else _as_n3("spawn_ned", spawn_ned, self.n)
        self.rng = np.random.default_rng(seed)
        self.spawn_ned = spawn.copy()
        self.ground = spawn[:, 2].copy()
        self.pos_ned = spawn.copy()
        self.vel_ned = np.zeros((self.n, 3))
        self.acc_ned = np.zeros((self.n, 3))
        self.quat = np.zeros((self.n, 4))
        yaw = np.zeros(self.n) if yaw0 is None else np.broadcast_to(np.asarray(yaw0, float), (self.n,))
        self.quat[:, 0] = np.cos(0.5 * yaw)
        self.quat[:, 3] = np.sin(0.5 * yaw)
        self.omega = np.zeros((self.n, 3))
        self._act = np.zeros((self.n, 4))
        self._vel_int = np.zeros((self.n, 3))
        self._veld = np.zeros((self.n, 3))
        self._yaw_hold = np.full(self.n, np.nan)
        self.battery_remaining = np.ones(self.n)
        self.landed = np.ones(self.n, dtype=bool)
        self._armed = np.zeros(self.n, dtype=bool)
        self.thrust_sp = np.zeros(self.n)
        self._P = np.empty((len(QuadParams._kernel_fields), self.n))
        self._zero_wind = np.zeros((self.n, 3))
        self.params.pack(self.n, self._P)  # validate now
        self.estimator = EstimatorBank(self.n, estimator, seed=seed, first=first, shared=estimator_shared,
                                       stagger_s=estimator_stagger_s)

    @property
    def est_pos_ned(self) -> np.ndarray:
        """(n, 3) estimated position (spawn frame, NED m): truth + estimate error."""
        return self.pos_ned + self.estimator.pos_err if self.estimator.active else self.pos_ned

    @property
    def est_vel_ned(self) -> np.ndarray:
        """(n, 3) estimated velocity (NED m/s): truth + estimate error."""
        return self.vel_ned + self.estimator.vel_err if self.estimator.active else self.vel_ned

    # ---- armed: a property so that assignments keep the array's dtype and identity ----
    @property
    def armed(self) -> np.ndarray:
        return self._armed

    @armed.setter
    def armed(self, value) -> None:
        self._armed[:] = np.broadcast_to(np.asarray(value, dtype=bool), (self.n,))

    @property
    def thrust(self) -> np.ndarray:
        """(n,) actual normalised collective thrust 0..1."""
        return self._act[:, 0] / np.broadcast_to(np.asarray(self.params.thrust_max_n, float), (self.n,))

    @property
    def hover_thrust(self) -> np.ndarray:
        """(n,) normalised thrust that balances gravity, m g / thrust_max_n."""
        return np.broadcast_to(np.asarray(self.params.hover_thrust(), float), (self.n,)).copy()

    @property
    def euler(self) -> np.ndarray:
        """(n, 3) roll, pitch, yaw (rad), ZYX convention."""
        w, x, y, z = self.quat.T
        roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return np.stack([roll, pitch, yaw], axis=1)

    @property
    def tilt(self) -> np.ndarray:
        """(n,) angle between the body z axis and the vertical (rad)."""
        w, x, y, z = self.quat.T
        return np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))

    def reset_integrators(self, mask=None) -> None:
        """Zero the velocity-PID integrators of the vehicles in ``mask`` (all if None)."""
        sel = slice(None) if mask is None else np.asarray(mask)
        self._vel_int[sel] = 0.0

    def step(self, dt: float, sp: Setpoints, wind_ned=None) -> None:
        """Advance the physics and the cascade by ``dt`` seconds (use 1/physics_hz).

        ``sp`` holds the setpoints (see :class:`Setpoints`); ``wind_ned`` is (n, 3) or (3,)
        air velocity in NED (m/s), or None for still air.
        """
        n = self.n
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"QuadBank.step: dt must be a positive finite number, got {dt!r}")
        if (sp.pos.shape != (n, 3) or sp.vel.shape != (n, 3) or sp.acc.shape != (n, 3)
                or sp.yaw.shape != (n,) or sp.yaw_rate.shape != (n,)):
            sp.validate(n)
        if wind_ned is None:
            wind = self._zero_wind
        else:
            wind = np.asarray(wind_ned, dtype=np.float64)
            if wind.shape != (n, 3):
                wind = np.ascontiguousarray(np.broadcast_to(wind, (n, 3)))
        self.params.pack(n, self._P)
        est = self.estimator
        est.step(dt, self.quat, self.acc_ned)
        quad_step_kernel(float(dt), self._P, self.pos_ned, self.vel_ned, self.acc_ned, self.quat,
                         self.omega, self._act, self._vel_int, self._veld, self._yaw_hold,
                         self.battery_remaining, self.landed, self._armed, self.ground,
                         self.thrust_sp, sp.pos, sp.vel, sp.acc, sp.yaw, sp.yaw_rate, wind,
                         est.pos_err, est.vel_err, est.att_err, est.hover_err)
